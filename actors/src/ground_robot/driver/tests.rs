//! The driver in closed loop with the car (100 Hz) at the scan rate (40 Hz), and the three
//! ways its command depends on its past: the delayed view, the held level, the branch.

use super::*;
use crate::ground_robot::world::car::turning_radius;
use crate::ground_robot::world::clearance;
use crate::ground_robot::world::track::{LapCounter, TRACKS};

const CAR_DT: f64 = 0.01;
const SCAN_DT: f64 = 0.025;

/// What a closed-loop drive did.
struct Drive {
    laps: u32,
    collided: bool,
    closest_m: f64,
    /// Per pass through a fork's middle: the fork, the branch committed to, the car's side.
    passes: Vec<(usize, Option<usize>, f64)>,
}

/// Drives `track` from its start until `laps` laps or `limit_s` simulated seconds.
fn drive(track: &Track, seed: u64, laps: u32, limit_s: f64) -> Drive {
    let car_params = CarParams::default();
    let mut driver = Driver::new(&DriverParams::default(), &car_params, seed).unwrap();
    let mut car = Car::new(track.start());
    let mut counter = LapCounter::new(track);
    let mut run = Drive {
        laps: 0,
        collided: false,
        closest_m: f64::INFINITY,
        passes: Vec::new(),
    };
    let mut stick = Joystick {
        class: STRAIGHT,
        speed_mps: 0.0,
    };
    let mut scans = 0u64;
    let mut last_s = track.progress(car.pose.position());
    for k in 0..(limit_s / CAR_DT) as u64 {
        let t = k as f64 * CAR_DT;
        if t + 1e-9 >= scans as f64 * SCAN_DT {
            stick = driver.command(t, &car, track);
            scans += 1;
        }
        car.step(
            &car_params,
            steer_of_class(stick.class, car_params.max_steer()),
            stick.speed_mps,
            CAR_DT,
        );
        counter.update(track, car.pose.position());
        run.closest_m = run
            .closest_m
            .min(clearance(track.walls(), car.centre(&car_params)) - car_params.radius_m);
        if car.collides(&car_params, track.walls()) {
            run.collided = true;
            break;
        }
        let (s, lateral) = track.locate(car.pose.position());
        for (i, f) in track.forks().iter().enumerate() {
            let mid = (f.split_s + f.merge_s) / 2.0;
            if last_s < mid && s >= mid && s - last_s < 1.0 {
                run.passes.push((i, driver.branch(), lateral));
            }
        }
        last_s = s;
        if counter.laps() >= laps {
            break;
        }
    }
    run.laps = counter.laps();
    run
}

#[test]
fn the_driver_laps_both_tracks_without_touching_a_wall() {
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        for seed in [1, 2] {
            let run = drive(&track, seed, 2, 300.0);
            assert!(
                !run.collided,
                "track {id}, seed {seed}: collided after {} laps",
                run.laps
            );
            assert!(run.laps >= 2, "track {id}, seed {seed}: {} laps", run.laps);
            assert!(
                run.closest_m > 0.05,
                "track {id}, seed {seed}: {} m from a wall",
                run.closest_m
            );
        }
    }
}

#[test]
fn the_driver_takes_both_branches_and_holds_the_one_it_chose() {
    for id in 0..TRACKS {
        let track = Track::new(id).unwrap();
        let run = drive(&track, 7, 5, 600.0);
        assert!(
            run.laps >= 5 && !run.collided,
            "track {id}: {} laps",
            run.laps
        );
        for fork in 0..track.forks().len() {
            let passes: Vec<_> = run.passes.iter().filter(|p| p.0 == fork).collect();
            assert!(
                passes.len() >= 5,
                "track {id}, fork {fork}: {} passes",
                passes.len()
            );
            for &&(_, branch, lateral) in &passes {
                // Beside the island, on the side of the branch chosen.
                let want = if branch == Some(LEFT) { 1.0 } else { -1.0 };
                assert!(
                    branch.is_some() && lateral * want > 0.5,
                    "track {id}: {branch:?} at {lateral} m"
                );
            }
            for b in [LEFT, RIGHT] {
                assert!(
                    passes.iter().any(|p| p.1 == Some(b)),
                    "track {id}, fork {fork}: never branch {b}"
                );
            }
        }
    }
}

/// The first branch a driver seeded `seed` commits to at track 0's start.
fn first_branch(seed: u64, track: &Track) -> Option<usize> {
    let mut d = Driver::new(&DriverParams::default(), &CarParams::default(), seed).unwrap();
    d.command(0.0, &Car::new(track.start()), track);
    d.branch()
}

#[test]
fn the_same_view_gives_another_command_after_another_choice() {
    let track = Track::new(0).unwrap();
    let fork = track.forks()[0];
    let seeds: Vec<_> = (0..32).map(|s| (s, first_branch(s, &track))).collect();
    let left = seeds
        .iter()
        .find(|s| s.1 == Some(LEFT))
        .expect("a seed going left")
        .0;
    let right = seeds
        .iter()
        .find(|s| s.1 == Some(RIGHT))
        .expect("a seed going right")
        .0;
    let car_params = CarParams::default();
    let mut drivers =
        [left, right].map(|seed| Driver::new(&DriverParams::default(), &car_params, seed).unwrap());
    // Exactly the same history for both: along the centreline at 1 m/s to past the split.
    let mut last = [Joystick {
        class: STRAIGHT,
        speed_mps: 0.0,
    }; 2];
    let mut k = 0;
    loop {
        let s = k as f64 * SCAN_DT;
        if s > fork.split_s + 0.5 {
            break;
        }
        let car = Car::new(track.pose_at(s, 0.0, 0.0));
        for (d, last) in drivers.iter_mut().zip(&mut last) {
            *last = d.command(s, &car, &track);
        }
        k += 1;
    }
    assert_eq!(drivers.map(|d| d.branch()), [Some(LEFT), Some(RIGHT)]);
    assert!(
        last[0].class > STRAIGHT && last[1].class < STRAIGHT,
        "{last:?}"
    );
}

#[test]
fn the_command_answers_the_view_a_reaction_time_ago() {
    let track = Track::new(0).unwrap();
    let car_params = CarParams::default();
    let command_after = |params: &DriverParams, past_heading: f64| {
        let mut d = Driver::new(params, &car_params, 0).unwrap();
        let mut last = None;
        // Half a second up the straight along x = 14, the same positions, the past ones
        // headed `past_heading` off the lane; the last view the same for both.
        for k in 0..=20 {
            let s = 14.0 + k as f64 * SCAN_DT;
            let turn = if k < 20 { past_heading } else { 0.0 };
            let car = Car::new(track.pose_at(s, 0.0, turn));
            last = Some(d.command(k as f64 * SCAN_DT, &car, &track));
        }
        last.unwrap()
    };
    let delayed = DriverParams::default();
    let (straight, swerved) = (command_after(&delayed, 0.0), command_after(&delayed, 0.4));
    assert_eq!(straight.class, STRAIGHT);
    assert!(
        swerved.class < STRAIGHT,
        "{swerved:?}: turned left, it should steer right"
    );
    // Without the delay the same last view is all that counts.
    let instant = DriverParams {
        reaction_s: 0.0,
        ..DriverParams::default()
    };
    assert_eq!(command_after(&instant, 0.0), command_after(&instant, 0.4));
}

#[test]
fn the_stick_holds_its_level_until_the_wanted_steer_moves_clearly() {
    let track = Track::new(0).unwrap();
    let car_params = CarParams::default();
    let params = DriverParams {
        reaction_s: 0.0,
        ..DriverParams::default()
    };
    let probe = Driver::new(&params, &car_params, 0).unwrap();
    // The level wanted at lateral offset `l` on the straight at s = 16.
    let pose = |l: f64| track.pose_at(16.0, l, 0.0);
    let level = |l: f64| {
        let p = pose(l);
        let s = track.progress(p.position());
        STRAIGHT as f64 + probe.pursue(&track, &p, s) / car_params.max_steer() * STRAIGHT as f64
    };
    // Right of the lane it wants to steer left; bisect for a wanted level of `x`.
    let offset_for = |x: f64| {
        let (mut lo, mut hi) = (-0.6, 0.0);
        for _ in 0..60 {
            let mid = (lo + hi) / 2.0;
            if level(mid) > x { lo = mid } else { hi = mid }
        }
        (lo + hi) / 2.0
    };
    let (one, between) = (offset_for(6.0), offset_for(5.6));
    assert!((level(between) - 5.6).abs() < 1e-6);
    let mut from_left = Driver::new(&params, &car_params, 0).unwrap();
    let mut from_straight = Driver::new(&params, &car_params, 0).unwrap();
    from_left.command(0.0, &Car::new(pose(one)), &track);
    from_straight.command(0.0, &Car::new(pose(0.0)), &track);
    assert_eq!((from_left.class(), from_straight.class()), (6, STRAIGHT));
    let here = Car::new(pose(between));
    let a = from_left.command(0.025, &here, &track);
    let b = from_straight.command(0.025, &here, &track);
    assert_eq!(
        (a.class, b.class),
        (6, STRAIGHT),
        "same pose, different held levels"
    );
    // Plain rounding would have given both the nearer level.
    let rounding = DriverParams {
        hysteresis_levels: 0.5,
        ..params
    };
    let mut d = Driver::new(&rounding, &car_params, 0).unwrap();
    assert_eq!(d.command(0.0, &here, &track).class, 6);
}

#[test]
fn levels_map_to_wheel_angles_and_back() {
    let max = CarParams::default().max_steer();
    assert_eq!(steer_of_class(STRAIGHT, max), 0.0);
    assert!((steer_of_class(0, max) + max).abs() < 1e-12);
    assert!((steer_of_class(LEVELS - 1, max) - max).abs() < 1e-12);
    assert!((steer_of_class(7, max) - 0.4 * max).abs() < 1e-12);
    assert_eq!(steer_of_class(99, max), max);
    for c in 0..LEVELS {
        assert_eq!(class_of_steer(steer_of_class(c, max), max), c);
    }
    assert_eq!(class_of_steer(f64::NAN, max), STRAIGHT);
    assert_eq!(class_of_steer(10.0, max), LEVELS - 1);
    // Full lock turns tighter than the tightest corner needs: 0.71 m.
    assert!(turning_radius(&CarParams::default(), max) < 0.75);
}

#[test]
fn bad_driver_params_are_refused() {
    let car = CarParams::default();
    let with = |f: &dyn Fn(&mut DriverParams)| {
        let mut p = DriverParams::default();
        f(&mut p);
        Driver::new(&p, &car, 0).map(|_| ())
    };
    assert_eq!(with(&|_| {}), Ok(()));
    assert!(matches!(
        with(&|p| p.reaction_s = -0.1),
        Err(DriverError::Negative {
            field: "reaction_s",
            ..
        })
    ));
    assert!(matches!(
        with(&|p| p.reaction_s = f64::INFINITY),
        Err(DriverError::Negative { .. })
    ));
    assert!(matches!(
        with(&|p| p.cruise_mps = 0.0),
        Err(DriverError::NotPositive {
            field: "cruise_mps",
            ..
        })
    ));
    assert!(matches!(
        with(&|p| p.lookahead_m = f64::NAN),
        Err(DriverError::NotPositive {
            field: "lookahead_m",
            ..
        })
    ));
    assert!(matches!(
        with(&|p| p.hysteresis_levels = 0.2),
        Err(DriverError::OutOfRange {
            field: "hysteresis_levels",
            ..
        })
    ));
    assert!(matches!(
        with(&|p| p.turn_slowdown = 1.0),
        Err(DriverError::OutOfRange {
            field: "turn_slowdown",
            ..
        })
    ));
    assert!(matches!(
        with(&|p| p.cruise_mps = 5.0),
        Err(DriverError::CruiseTooFast { .. })
    ));
    let bad_car = CarParams {
        wheelbase_m: 0.0,
        ..car
    };
    assert!(matches!(
        Driver::new(&DriverParams::default(), &bad_car, 0),
        Err(DriverError::Car(CarError::NotPositive {
            field: "wheelbase_m",
            ..
        }))
    ));
    let unknown = serde_json::from_str::<DriverParams>(r#"{"reaction": 0.2}"#);
    assert!(unknown.unwrap_err().to_string().contains("reaction"));
}
