//! The world against geometry worked out by hand: rays in a square room, a point beside a
//! wall, the bicycle model's circle and actuator lags, the tracks' walls, the lap counter
//! and the LIDAR's statistics ([`lidar`]).

mod lidar;

use std::f64::consts::{FRAC_PI_4, PI, TAU};

use super::car::{Car, CarError, CarParams, turning_radius};
use super::track::{LapCounter, TRACKS, Track, TrackError};
use super::{Pose, Segment, Vector2, clearance, ray_cast};

/// A closed square room, `half` m to each side of the origin.
pub(super) fn room(half: f64) -> Vec<Segment> {
    let h = half;
    vec![
        Segment::new(-h, -h, h, -h),
        Segment::new(h, -h, h, h),
        Segment::new(h, h, -h, h),
        Segment::new(-h, h, -h, -h),
    ]
}

pub(super) fn unit(a: f64) -> Vector2<f64> {
    Vector2::new(a.cos(), a.sin())
}

#[test]
fn rays_from_a_room_centre_match_the_analytic_ranges() {
    let walls = room(2.0);
    // 720 bearings, the exact diagonals (corners) among them.
    for k in 0..720 {
        let a = k as f64 * TAU / 720.0;
        let want = 2.0 / a.cos().abs().max(a.sin().abs());
        let got = ray_cast(&walls, Vector2::zeros(), unit(a), 10.0);
        assert!((got - want).abs() < 1e-9, "bearing {a}: {got} vs {want}");
    }
    let corner = ray_cast(&walls, Vector2::zeros(), unit(FRAC_PI_4), 10.0);
    assert!(
        (corner - 2.0 * 2f64.sqrt()).abs() < 1e-9,
        "into the corner: {corner}"
    );
    // Off centre: the nearer wall on each axis.
    let o = Vector2::new(0.5, -0.3);
    for (a, want) in [(0.0, 1.5), (PI / 2.0, 2.3), (PI, 2.5), (-PI / 2.0, 1.7)] {
        let got = ray_cast(&walls, o, unit(a), 10.0);
        assert!((got - want).abs() < 1e-9, "from {o:?} at {a}: {got}");
    }
}

#[test]
fn a_ray_parallel_to_a_wall_passes_it_by() {
    let beside = Segment::new(0.0, 1.0, 5.0, 1.0);
    let across = Segment::new(3.0, -1.0, 3.0, 2.0);
    let got = ray_cast(
        &[beside, across],
        Vector2::new(0.0, 0.5),
        Vector2::x(),
        10.0,
    );
    assert!((got - 3.0).abs() < 1e-12, "{got}");
    // Along the wall's own line: no return either.
    let along = ray_cast(&[beside], Vector2::new(-1.0, 1.0), Vector2::x(), 10.0);
    assert_eq!(along, 10.0);
}

#[test]
fn a_ray_that_misses_everything_reads_max_range() {
    let walls = [Segment::new(1.0, 1.0, 2.0, 1.0)];
    assert_eq!(ray_cast(&walls, Vector2::zeros(), Vector2::x(), 7.5), 7.5);
    assert_eq!(ray_cast(&[], Vector2::zeros(), Vector2::x(), 7.5), 7.5);
    // A wall beyond the range is not seen.
    let far = [Segment::new(9.0, -1.0, 9.0, 1.0)];
    assert_eq!(ray_cast(&far, Vector2::zeros(), Vector2::x(), 7.5), 7.5);
}

#[test]
fn a_wall_behind_the_origin_is_not_hit() {
    let behind = Segment::new(-2.0, -1.0, -2.0, 1.0);
    assert_eq!(
        ray_cast(&[behind], Vector2::zeros(), Vector2::x(), 10.0),
        10.0
    );
    let got = ray_cast(&[behind], Vector2::zeros(), -Vector2::x(), 10.0);
    assert!((got - 2.0).abs() < 1e-12);
}

#[test]
fn clearance_is_the_distance_to_the_nearest_point_of_a_wall() {
    let wall = [Segment::new(0.0, 0.0, 4.0, 0.0)];
    for (p, want) in [
        (Vector2::new(2.0, 3.0), 3.0),
        (Vector2::new(-3.0, 4.0), 5.0),
        (Vector2::new(5.0, 0.0), 1.0),
        (Vector2::new(1.0, 0.0), 0.0),
    ] {
        let got = clearance(&wall, p);
        assert!((got - want).abs() < 1e-12, "{p:?}: {got}");
    }
    let walls = room(2.0);
    assert!((clearance(&walls, Vector2::new(1.5, 0.2)) - 0.5).abs() < 1e-12);
}

/// The circle through `points` by least squares (x² + y² + D x + E y + F = 0): centre,
/// radius.
fn fit_circle(points: &[Vector2<f64>]) -> (Vector2<f64>, f64) {
    let mut a = nalgebra::Matrix3::zeros();
    let mut b = nalgebra::Vector3::zeros();
    for p in points {
        let row = nalgebra::Vector3::new(p.x, p.y, 1.0);
        a += row * row.transpose();
        b -= row * p.norm_squared();
    }
    let x = a.lu().solve(&b).expect("points span a circle");
    let centre = Vector2::new(-x[0] / 2.0, -x[1] / 2.0);
    (centre, (centre.norm_squared() - x[2]).sqrt())
}

#[test]
fn a_steady_turn_closes_on_the_bicycle_models_circle() {
    let p = CarParams::default();
    for deg in [-25.0, 5.0, 12.0, 25.0] {
        let steer = f64::to_radians(deg);
        let mut car = Car::new(Pose::default());
        let dt = 0.01;
        for _ in 0..300 {
            car.step(&p, steer, 1.0, dt);
        }
        let radius = turning_radius(&p, steer);
        let lap = (TAU * radius / car.speed / dt).ceil() as usize;
        let points: Vec<_> = (0..lap)
            .map(|_| {
                car.step(&p, steer, 1.0, dt);
                car.pose.position()
            })
            .collect();
        let (_, fitted) = fit_circle(&points);
        assert!(
            (fitted / radius - 1.0).abs() < 0.01,
            "{deg}°: fitted {fitted} m, L/tan δ {radius} m"
        );
    }
    assert_eq!(turning_radius(&p, 0.0), f64::INFINITY);
    assert!((turning_radius(&p, p.max_steer()) - 0.33 / 25f64.to_radians().tan()).abs() < 1e-12);
}

#[test]
fn the_steering_servo_lags_slews_and_stops_at_its_limit() {
    let p = CarParams::default();
    // A step small enough for the slew limit not to bind: 63 % after one time constant.
    let dt = 0.001;
    let mut car = Car::new(Pose::default());
    let cmd = 10f64.to_radians();
    for _ in 0..(p.steer_tau_s / dt).round() as usize {
        car.step(&p, cmd, 0.0, dt);
    }
    let fraction = car.steer / cmd;
    assert!(
        (fraction - (1.0 - (-1.0f64).exp())).abs() < 0.01,
        "{fraction}"
    );
    // Full lock across: the slew limit binds.
    let mut car = Car::new(Pose::default());
    car.steer = p.max_steer();
    let before = car.steer;
    car.step(&p, -p.max_steer(), 0.0, 0.01);
    let rate = (before - car.steer) / 0.01;
    assert!(
        (rate - p.max_steer_rate_deg_s.to_radians()).abs() < 1e-9,
        "{rate}"
    );
    // Beyond the limit: held at it.
    let mut car = Car::new(Pose::default());
    for _ in 0..200 {
        car.step(&p, 1.2, 1.0, 0.01);
        assert!(car.steer <= p.max_steer() + 1e-12);
    }
    assert!((car.steer - p.max_steer()).abs() < 1e-6);
    assert!(car.speed <= p.max_speed_mps);
}

#[test]
fn the_speed_loop_obeys_its_acceleration_limit_and_non_finite_commands_stop() {
    let p = CarParams::default();
    let mut car = Car::new(Pose::default());
    car.step(&p, 0.0, 10.0, 0.01);
    assert!(
        (car.speed - p.max_accel_mps2 * 0.01).abs() < 1e-12,
        "{}",
        car.speed
    );
    for _ in 0..500 {
        car.step(&p, 0.2, 1.0, 0.01);
    }
    assert!((car.speed - 1.0).abs() < 1e-6);
    for _ in 0..500 {
        car.step(&p, f64::NAN, 1.0, 0.01);
    }
    assert!(car.speed.abs() < 1e-6 && car.steer.abs() < 1e-6, "{car:?}");
    let still = car;
    car.step(&p, 0.1, 1.0, f64::NAN);
    car.step(&p, 0.1, 1.0, -0.01);
    assert_eq!(car, still);
}

#[test]
fn driving_into_a_wall_collides_and_free_space_does_not() {
    let p = CarParams::default();
    let walls = room(2.0);
    let mut car = Car::new(Pose::default());
    assert!(!car.collides(&p, &walls));
    let mut hit_at = None;
    for k in 0..1000 {
        car.step(&p, 0.0, 1.0, 0.01);
        if car.collides(&p, &walls) {
            hit_at = Some(k);
            break;
        }
    }
    assert!(hit_at.is_some(), "never hit the wall");
    let front = car.centre(&p).x + p.radius_m;
    assert!(
        (front - 2.0).abs() < 0.02,
        "collision reported {front} m from the wall"
    );
    // Every pose on either track's lanes is free (the left branch's inside a fork: the
    // centreline there runs into the island).
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        let mut s = 0.0;
        while s < track.length() {
            let lateral: f64 = track.forks().iter().map(|f| f.offset(s, 0)).sum();
            let car = Car::new(track.pose_at(s, lateral, 0.0));
            assert!(!car.collides(&p, track.walls()), "track {id} at {s}");
            s += 0.05;
        }
    }
}

#[test]
fn bad_car_params_are_refused() {
    assert_eq!(CarParams::default().validate(), Ok(()));
    let bad = CarParams {
        wheelbase_m: -0.1,
        ..CarParams::default()
    };
    assert!(matches!(
        bad.validate(),
        Err(CarError::NotPositive {
            field: "wheelbase_m",
            ..
        })
    ));
    let bad = CarParams {
        steer_tau_s: f64::NAN,
        ..CarParams::default()
    };
    assert!(matches!(
        bad.validate(),
        Err(CarError::NotPositive {
            field: "steer_tau_s",
            ..
        })
    ));
    let bad = CarParams {
        max_steer_deg: 90.0,
        ..CarParams::default()
    };
    assert_eq!(bad.validate(), Err(CarError::SteerTooLarge(90.0)));
    let unknown = serde_json::from_str::<CarParams>(r#"{"wheelbase": 0.3}"#);
    assert!(unknown.unwrap_err().to_string().contains("wheelbase"));
    let partial: CarParams = serde_json::from_str(r#"{"radius_m": 0.2}"#).unwrap();
    assert_eq!(partial.radius_m, 0.2);
    assert_eq!(partial.wheelbase_m, 0.33);
}

#[test]
fn the_tracks_walls_form_closed_loops_that_do_not_cross() {
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        let walls = track.walls();
        let close = |p: Vector2<f64>, q: Vector2<f64>| (p - q).norm() < 1e-9;
        for (i, w) in walls.iter().enumerate() {
            assert!((w.b - w.a).norm() > 1e-6, "track {id}: wall {i} is a point");
            // Each end meets exactly one other wall's end: closed loops.
            for end in [w.a, w.b] {
                let meets = walls
                    .iter()
                    .enumerate()
                    .filter(|&(j, v)| j != i && (close(v.a, end) || close(v.b, end)))
                    .count();
                assert_eq!(meets, 1, "track {id}: wall {i}'s end {end:?}");
            }
        }
        // No two walls cross (sharing an end is not crossing).
        let cross = |p: Vector2<f64>, q: Vector2<f64>| p.x * q.y - p.y * q.x;
        for (i, w) in walls.iter().enumerate() {
            for v in &walls[i + 1..] {
                if close(w.a, v.a) || close(w.a, v.b) || close(w.b, v.a) || close(w.b, v.b) {
                    continue;
                }
                let (e, f) = (w.b - w.a, v.b - v.a);
                let d = cross(e, f);
                if d.abs() < 1e-12 {
                    continue;
                }
                let t = cross(v.a - w.a, f) / d;
                let u = cross(v.a - w.a, e) / d;
                assert!(
                    !((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)),
                    "track {id}: {w:?} crosses {v:?}"
                );
            }
        }
    }
}

#[test]
fn the_tracks_have_their_sizes_forks_and_clear_lanes() {
    assert_eq!(Track::new(2).unwrap_err(), TrackError::Unknown { id: 2 });
    let lengths = [48.0, 54.0 + 3.0 * 2f64.sqrt()];
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        assert_eq!(track.id(), id);
        assert!(
            (track.length() - lengths[id]).abs() < 1e-9,
            "{}",
            track.length()
        );
        assert_eq!(track.forks().len(), id + 1);
        let (lo, hi) = track.bounds();
        assert!(hi.x - lo.x > 10.0 && hi.y - lo.y > 8.0);
        let mut s = 0.0;
        while s < track.length() {
            let (c, _) = track.centreline(s);
            let narrowest = if id == 0 { 0.7 } else { 0.6 };
            let in_fork = track.forks().iter().any(|f| f.contains(s));
            assert!(
                in_fork || clearance(track.walls(), c) >= narrowest - 1e-9,
                "track {id}, centreline at {s}"
            );
            for f in track.forks().iter().filter(|f| f.contains(s)) {
                for branch in 0..2 {
                    let pose = track.pose_at(s, f.offset(s, branch), 0.0);
                    let room = clearance(track.walls(), pose.position());
                    assert!(room > 0.4, "track {id}, branch {branch} at {s}: {room} m");
                }
            }
            s += 0.02;
        }
        // Between the island's ends the branches are on either side of a wall: the
        // centreline there is inside the island, next to its walls.
        for f in track.forks() {
            let mid = (f.split_s + f.merge_s) / 2.0;
            let (c, _) = track.centreline(mid);
            assert!(
                clearance(track.walls(), c) < 0.31,
                "track {id}: no island at {mid}"
            );
            assert!(
                (f.offset(mid, 0) - 0.9).abs() < 1e-12 && (f.offset(mid, 1) + 0.9).abs() < 1e-12
            );
        }
    }
}

#[test]
fn progress_and_pose_at_agree() {
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        assert_eq!(track.progress(track.start().position()), 0.0);
        let mut checked = 0;
        for k in 0..80 {
            let s = k as f64 * track.length() / 80.0;
            let (_, t) = track.centreline(s);
            // On a straight a metre either way: the nearest centreline point is the one
            // offset from.
            if (0..2).any(|j| (track.centreline(s + [-1.0, 1.0][j]).1 - t).norm() > 1e-9) {
                continue;
            }
            let p = track.pose_at(s, 0.2, 0.3);
            let heading = super::wrap_angle(t.y.atan2(t.x) + 0.3);
            assert!((p.heading - heading).abs() < 1e-12);
            let (got, lateral) = track.locate(p.position());
            assert!(
                (got - s).abs() < 1e-9 && (lateral - 0.2).abs() < 1e-9,
                "track {id} at {s}"
            );
            checked += 1;
        }
        assert!(checked > 30, "track {id}: {checked}");
        // Wrapping: a lap and a bit is the bit.
        let a = track.pose_at(track.length() + 1.0, 0.0, 0.0);
        let b = track.pose_at(1.0, 0.0, 0.0);
        assert!((a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9);
        assert!((track.progress(b.position()) - 1.0).abs() < 1e-9);
    }
}

#[test]
fn the_lap_counter_counts_whole_loops_and_not_reversing() {
    let track = Track::new(0).unwrap();
    let len = track.length();
    let at = |s: f64| track.pose_at(s, 0.1, 0.0).position();
    // Two and a half loops forward: two laps, each reported once.
    let mut laps = LapCounter::new(&track);
    let mut reported = 0;
    let mut s = 0.0;
    while s < 2.5 * len {
        reported += laps.update(&track, at(s)) as u32;
        s += 0.1;
    }
    assert_eq!((laps.laps(), reported), (2, 2));
    // Back and forth over the start line: nothing.
    let mut laps = LapCounter::new(&track);
    for k in 0..3 {
        for s in (0..40).map(|i| 2.0 - 0.1 * i as f64) {
            assert!(!laps.update(&track, at(s)), "reversing, pass {k}");
        }
        for s in (0..40).map(|i| -2.0 + 0.1 * i as f64) {
            assert!(!laps.update(&track, at(s)), "forward again, pass {k}");
        }
    }
    assert_eq!(laps.laps(), 0);
    // After a lap, back over the line and forward again: still one.
    let mut laps = LapCounter::new(&track);
    let mut reported = 0;
    let path = (0..=490).map(|i| 0.1 * i as f64);
    let back = (0..40).map(|i| 49.0 - 0.1 * i as f64);
    let forth = (0..40).map(|i| 45.0 + 0.1 * i as f64);
    for s in path.chain(back).chain(forth) {
        reported += laps.update(&track, at(s)) as u32;
    }
    assert_eq!((laps.laps(), reported), (1, 1));
    // A lap driven backwards does not count; nor does a teleport across half the lap.
    let mut laps = LapCounter::new(&track);
    let mut s = 0.0;
    while s > -1.2 * len {
        laps.update(&track, at(s));
        s -= 0.1;
    }
    assert_eq!(laps.laps(), 0);
    let mut laps = LapCounter::new(&track);
    laps.update(&track, at(1.0));
    laps.update(&track, at(1.0 + len / 2.0));
    assert!(laps.travelled().abs() < 1e-9);
    assert!(!laps.update(&track, at(f64::NAN)));
}
