//! The LIDAR against brute-force ray casting, and its buffer check, range clamp, dropout,
//! noise and seeding.

use super::super::lidar::{LidarError, LidarParams, MAX_BEAMS, scan};
use super::super::track::{TRACKS, Track};
use super::super::{Pose, ray_cast};
use super::{room, unit};
use crate::ground_robot::seeded;

#[test]
fn a_scan_culled_by_bearing_matches_brute_force_ray_casting() {
    let p = LidarParams {
        noise_m: 0.0,
        dropout: 0.0,
        ..LidarParams::default()
    };
    let mut out = vec![0f32; p.beams];
    let mut rng = seeded(1);
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        for k in 0..25 {
            let s = k as f64 * track.length() / 25.0;
            let pose = track.pose_at(s, 0.3 * (k as f64).sin(), 0.5 * (k as f64).cos());
            scan(&p, track.walls(), pose, &mut rng, &mut out).unwrap();
            for (i, &r) in out.iter().enumerate() {
                let a = pose.heading + p.angle(i);
                let want = ray_cast(track.walls(), pose.position(), unit(a), p.max_range_m);
                assert!(
                    (r as f64 - want).abs() < 1e-5,
                    "track {id}, s {s}, beam {i}: {r} vs {want}"
                );
            }
        }
    }
}

#[test]
fn the_lidar_sees_walls_around_both_laps() {
    let p = LidarParams::default();
    let mut out = vec![0f32; p.beams];
    let mut rng = seeded(2);
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        let (mut hits, mut beams) = (0, 0);
        for k in 0..100 {
            let pose = track.pose_at(k as f64 * track.length() / 100.0, 0.0, 0.0);
            scan(&p, track.walls(), pose, &mut rng, &mut out).unwrap();
            hits += out
                .iter()
                .filter(|&&r| r > 0.0 && r < p.max_range_m as f32)
                .count();
            beams += out.len();
        }
        let seen = hits as f64 / beams as f64;
        assert!(seen > 0.9, "track {id}: {seen} of beams hit a wall");
    }
}

#[test]
fn a_scan_checks_its_buffer_and_clamps_to_its_range() {
    let p = LidarParams::default();
    let mut rng = seeded(3);
    let mut short = vec![0f32; 10];
    assert_eq!(
        scan(&p, &room(2.0), Pose::default(), &mut rng, &mut short),
        Err(LidarError::Length {
            beams: 1081,
            got: 10
        })
    );
    let mut out = vec![0f32; p.beams];
    let nan = Pose {
        x: f64::NAN,
        ..Pose::default()
    };
    assert_eq!(
        scan(&p, &room(2.0), nan, &mut rng, &mut out),
        Err(LidarError::Pose)
    );
    // A 1 m LIDAR in a 4 m room, and one in an empty world: every return at the range.
    let short_range = LidarParams {
        max_range_m: 1.0,
        dropout: 0.0,
        ..p
    };
    scan(
        &short_range,
        &room(2.0),
        Pose::default(),
        &mut rng,
        &mut out,
    )
    .unwrap();
    assert!(out.iter().all(|&r| r == 1.0));
    scan(&short_range, &[], Pose::default(), &mut rng, &mut out).unwrap();
    assert!(out.iter().all(|&r| r == 1.0));
    // Noise near the range never reads past it.
    let noisy = LidarParams {
        noise_m: 0.5,
        dropout: 0.0,
        max_range_m: 2.1,
        ..p
    };
    scan(&noisy, &room(2.0), Pose::default(), &mut rng, &mut out).unwrap();
    assert!(out.iter().all(|&r| (0.0..=2.1).contains(&r)));
}

#[test]
fn dropout_and_noise_are_as_configured_and_seeded() {
    let walls = room(3.0);
    let pose = Pose {
        x: 0.2,
        y: -0.4,
        heading: 0.3,
    };
    let clean = LidarParams {
        noise_m: 0.0,
        dropout: 0.0,
        ..LidarParams::default()
    };
    let mut truth = vec![0f32; clean.beams];
    scan(&clean, &walls, pose, &mut seeded(0), &mut truth).unwrap();
    let p = LidarParams {
        noise_m: 0.05,
        dropout: 0.2,
        ..LidarParams::default()
    };
    let mut out = vec![0f32; p.beams];
    let mut rng = seeded(4);
    let (mut dropped, mut n, mut sum2) = (0usize, 0usize, 0.0);
    for _ in 0..20 {
        scan(&p, &walls, pose, &mut rng, &mut out).unwrap();
        for (&r, &t) in out.iter().zip(&truth) {
            if r == 0.0 {
                dropped += 1;
            } else {
                n += 1;
                sum2 += (r as f64 - t as f64).powi(2);
            }
        }
    }
    let fraction = dropped as f64 / (20 * p.beams) as f64;
    assert!((fraction - 0.2).abs() < 0.01, "dropout {fraction}");
    let sigma = (sum2 / n as f64).sqrt();
    assert!((sigma / 0.05 - 1.0).abs() < 0.03, "noise σ {sigma}");
    // The same seed, the same scan; another seed, another.
    let mut a = vec![0f32; p.beams];
    let mut b = vec![0f32; p.beams];
    scan(&p, &walls, pose, &mut seeded(9), &mut a).unwrap();
    scan(&p, &walls, pose, &mut seeded(9), &mut b).unwrap();
    assert_eq!(a, b);
    scan(&p, &walls, pose, &mut seeded(10), &mut b).unwrap();
    assert_ne!(a, b);
}

#[test]
fn bad_lidar_params_are_refused() {
    let ok = LidarParams::default();
    assert_eq!(ok.validate(), Ok(()));
    assert!((ok.angle(0) + 135f64.to_radians()).abs() < 1e-12);
    assert!((ok.angle(1080) - 135f64.to_radians()).abs() < 1e-12);
    assert!((ok.angle(540)).abs() < 1e-12);
    let with = |f: &dyn Fn(&mut LidarParams)| {
        let mut p = ok;
        f(&mut p);
        p.validate()
    };
    assert_eq!(with(&|p| p.beams = 0), Err(LidarError::Beams(0)));
    assert_eq!(
        with(&|p| p.beams = MAX_BEAMS + 1),
        Err(LidarError::Beams(MAX_BEAMS + 1))
    );
    assert_eq!(with(&|p| p.beams = MAX_BEAMS), Ok(()));
    assert!(matches!(
        with(&|p| p.max_range_m = 0.0),
        Err(LidarError::NotPositive {
            field: "max_range_m",
            ..
        })
    ));
    assert!(matches!(
        with(&|p| p.rate_hz = -40.0),
        Err(LidarError::NotPositive {
            field: "rate_hz",
            ..
        })
    ));
    assert_eq!(
        with(&|p| p.fov_deg = 400.0),
        Err(LidarError::FovTooWide(400.0))
    );
    assert_eq!(with(&|p| p.noise_m = -0.01), Err(LidarError::Noise(-0.01)));
    assert_eq!(with(&|p| p.dropout = 1.0), Err(LidarError::Dropout(1.0)));
    let bad = LidarParams { beams: 0, ..ok };
    let mut out = vec![];
    assert_eq!(
        scan(&bad, &[], Pose::default(), &mut seeded(0), &mut out),
        Err(LidarError::Beams(0))
    );
    let unknown = serde_json::from_str::<LidarParams>(r#"{"beam": 10}"#);
    assert!(unknown.unwrap_err().to_string().contains("beam"));
}
