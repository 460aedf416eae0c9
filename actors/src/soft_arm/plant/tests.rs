//! The plant against the paper's figures and against its own contract.

use rand::SeedableRng;

use super::calibration::{
    CalibrationTable, HEAVIEST_PAYLOAD_KG, SAMPLE_PERIOD_S, babbled_extents, calibration,
};
use super::*;

fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(seed)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn plant(payload_kg: f64) -> Plant {
    Plant::new(&PlantParams::default(), payload_kg).expect("the defaults are valid")
}

/// Each figure's tolerance says what the model fits: the steady-state extremes and the rest
/// pose exactly (they fix d, ε_max and the frame offset), the babbled box and the x/y shrink
/// to about 10 % (two fitted stiffness/strain parameters against four targets), and the z
/// shrink only to about 9 points short of the paper's 50 % (see docs/soft_arm.md).
#[test]
fn calibration_figures_are_within_what_the_model_can_fit() {
    let figures = calibration(&PlantParams::default()).expect("calibration runs");
    // `cargo test -p actors --lib calibration_figures -- --nocapture` prints the docs' table.
    println!("{}", CalibrationTable(&figures));
    let tolerances = [
        ("rest length, proximal (hanging)", 2.0),
        ("rest length, distal (hanging)", 2.0),
        ("elongation, 3 chambers at 400 kPa", 0.3),
        ("bending, 1 chamber at 400 kPa", 1.0),
        ("rest tip z", 0.5),
        ("babbled ee x extent, 0 g", 50.0),
        ("babbled ee y extent, 0 g", 50.0),
        ("babbled ee z extent, 0 g", 17.0),
        ("165 g shrink of the x range", 3.0),
        ("165 g shrink of the y range", 3.0),
        ("165 g shrink of the z range", 12.0),
    ];
    assert_eq!(figures.len(), tolerances.len());
    for (figure, (name, tolerance)) in figures.iter().zip(tolerances) {
        assert_eq!(figure.name, name);
        assert!(
            figure.residual().abs() <= tolerance,
            "{name}: paper {} ours {} {} (tolerance {tolerance})",
            figure.paper,
            figure.ours,
            figure.unit
        );
    }
    // The payload shrinks z more than x and y, as on the robot, though not twice as much.
    let shrink = |i: usize| figures[i].ours;
    assert!(shrink(10) > shrink(8) + 10.0 && shrink(10) > shrink(9) + 10.0);
    let table = CalibrationTable(&figures).to_string();
    assert!(table.starts_with("| figure | paper | ours | residual | unit |"));
    assert_eq!(table.lines().count(), 2 + figures.len());
}

#[test]
fn babbling_stays_within_the_used_range_and_covers_it() {
    let mut r = rng(7);
    let mut tau = [0.0; 6];
    let (mut lo, mut hi) = ([f64::INFINITY; 6], [f64::NEG_INFINITY; 6]);
    for _ in 0..20_000 {
        let before = tau;
        babble_step(&mut tau, &mut r, babble::BABBLE_DELTA_KPA);
        for i in 0..6 {
            assert!((0.0..=USED_KPA).contains(&tau[i]), "{tau:?}");
            assert!((tau[i] - before[i]).abs() <= 70.0 + 1e-9);
            lo[i] = lo[i].min(tau[i]);
            hi[i] = hi[i].max(tau[i]);
        }
    }
    // Clipping, not reflecting: every chamber sits at both bounds at some point.
    assert!(lo.iter().all(|&v| v == 0.0) && hi.iter().all(|&v| v == USED_KPA));
    // A bad delta only clips.
    let mut out_of_range = [500.0, -3.0, 100.0, 0.0, 350.0, f64::NAN];
    babble_step(&mut out_of_range, &mut r, f64::NAN);
    assert_eq!(out_of_range, [350.0, 0.0, 100.0, 0.0, 350.0, 0.0]);
}

#[test]
fn a_step_lags_the_valves_and_the_material_then_settles_within_a_second_or_so() {
    let mut arm = plant(0.0);
    let rest = arm.points().ee;
    arm.command(&[300.0, 0.0, 0.0, 300.0, 0.0, 0.0])
        .expect("in range");
    let mut track = Vec::new();
    for _ in 0..50 {
        arm.advance(SAMPLE_PERIOD_S);
        track.push(arm.points().ee);
    }
    let last = track[49];
    let total = distance(rest, last);
    // Chamber 1 lies on +x: pressurising it bends the arm towards −x.
    assert!(last[0] < -0.1 && last[1].abs() < 1e-9, "{last:?}");
    let progress = |k: usize| distance(rest, track[k]) / total;
    assert!(progress(0) < 0.05, "0.1 s: {}", progress(0));
    assert!(progress(2) < 0.6, "0.3 s: {}", progress(2));
    assert!(progress(9) > 0.9, "1 s: {}", progress(9));
    assert!(
        distance(track[19], last) < 1e-3,
        "2 s is within 1 mm of 5 s"
    );
    // Chamber pressures follow the set-point too, through the valve's lag.
    let p = arm.pressures();
    assert!((p[0] - 300.0).abs() < 1e-6 && p[1] == 0.0 && (p[3] - 300.0).abs() < 1e-6);
}

#[test]
fn the_payload_lowers_the_tip_and_shrinks_the_reach() {
    let weights = [0.0, 0.050, 0.115, 0.130, HEAVIEST_PAYLOAD_KG];
    let mut rest_z = Vec::new();
    let mut reach = Vec::new();
    for kg in weights {
        let mut arm = plant(kg);
        rest_z.push(arm.points().ee[2]);
        arm.command(&[300.0, 0.0, 0.0, 300.0, 0.0, 0.0])
            .expect("in range");
        arm.advance(5.0);
        reach.push(arm.points().ee[0].abs());
    }
    for k in 1..weights.len() {
        assert!(rest_z[k] < rest_z[k - 1], "{rest_z:?}");
        assert!(reach[k] < reach[k - 1] - 1e-3, "{reach:?}");
    }
    let p = PlantParams::default();
    let free = babbled_extents(&p, 0.0, 2000, 5).expect("runs");
    let loaded = babbled_extents(&p, HEAVIEST_PAYLOAD_KG, 2000, 5).expect("runs");
    for a in 0..3 {
        assert!(loaded[a] < 0.9 * free[a], "axis {a}: {free:?} {loaded:?}");
    }
    // Changing the payload on a running plant moves it to the loaded rest.
    let mut arm = plant(0.0);
    arm.set_payload(HEAVIEST_PAYLOAD_KG).expect("in range");
    arm.advance(3.0);
    assert!((arm.points().ee[2] - rest_z[4]).abs() < 1e-6);
}

#[test]
fn bad_pressures_are_refused_and_the_previous_command_kept() {
    let mut arm = plant(0.0);
    arm.command(&[100.0; 6]).expect("in range");
    for bad in [f64::NAN, -1.0, 401.0, f64::INFINITY] {
        let mut kpa = [200.0; 6];
        kpa[4] = bad;
        match arm.command(&kpa) {
            Err(PlantError::Pressure { chamber: 4, kpa }) => {
                assert!(kpa.to_bits() == bad.to_bits())
            }
            other => panic!("{bad}: {other:?}"),
        }
        assert_eq!(arm.commanded(), [100.0; 6]);
    }
    let message = arm.command(&[0.0, 0.0, 0.0, 0.0, -1.0, 0.0]).unwrap_err();
    assert!(
        message.to_string().contains("distal chamber 2"),
        "{message}"
    );
    arm.advance(2.0);
    for p in arm.pressures() {
        assert!((p - 100.0).abs() < 1e-6);
    }
    // The limits themselves are accepted.
    arm.command(&[0.0, MAX_KPA, 0.0, 0.0, 0.0, MAX_KPA])
        .expect("0 and 400 kPa are in range");
}

#[test]
fn bad_payloads_and_parameters_are_refused_by_name() {
    let p = PlantParams::default();
    for kg in [-0.01, f64::NAN, 1.0] {
        assert!(matches!(
            Plant::new(&p, kg),
            Err(PlantError::Payload { .. })
        ));
        assert!(plant(0.0).set_payload(kg).is_err());
    }
    let cases: [(PlantParams, &str); 4] = [
        (
            PlantParams {
                rest_length_m: 0.0,
                ..p.clone()
            },
            "plant.rest_length_m",
        ),
        (
            PlantParams {
                chamber_offset_m: 0.2,
                ..p.clone()
            },
            "plant.chamber_offset_m",
        ),
        (
            PlantParams {
                substep_s: 0.05,
                ..p.clone()
            },
            "plant.substep_s",
        ),
        (
            PlantParams {
                gravity_m_s2: f64::NAN,
                ..p.clone()
            },
            "plant.gravity_m_s2",
        ),
    ];
    for (bad, field) in cases {
        let e = bad.validate("plant.").unwrap_err();
        assert_eq!(e.field, field);
    }
    let parsed: PlantParams = serde_json::from_str("{}").expect("every field has a default");
    assert_eq!(parsed, p);
    assert!(serde_json::from_str::<PlantParams>(r#"{"stiffness": 1}"#).is_err());
}

#[test]
fn the_same_commands_give_the_same_motion_and_split_advances_match_whole_ones() {
    let run = |split: bool| {
        let mut arm = plant(0.115);
        let mut r = rng(3);
        let mut tau = [0.0; 6];
        let mut out = Vec::new();
        for _ in 0..300 {
            babble_step(&mut tau, &mut r, 70.0);
            arm.command(&tau).expect("babbling stays in range");
            if split {
                arm.advance(0.05);
                arm.advance(0.05);
            } else {
                arm.advance(0.1);
            }
            out.push(arm.points());
        }
        out
    };
    assert_eq!(run(false), run(false));
    assert_eq!(run(false), run(true));
}

#[test]
fn rest_is_the_settled_hanging_pose() {
    let mut arm = plant(0.0);
    let at_rest = arm.points();
    // Straight down from the base plate, the mid-section a module below it.
    let p = PlantParams::default();
    assert!(at_rest.ee[0].abs() < 1e-12 && at_rest.ee[1].abs() < 1e-12);
    let mid_drop = p.base_plate_z_m - at_rest.mid[2];
    assert!((mid_drop - p.rest_length_m).abs() < 2e-3, "{mid_drop}");
    // The analytic rest is the dynamics' own equilibrium: nothing moves.
    arm.advance(3.0);
    assert!(distance(arm.points().ee, at_rest.ee) < 1e-9);
    let mut r = rng(11);
    let mut tau = [0.0; 6];
    for _ in 0..50 {
        babble_step(&mut tau, &mut r, 70.0);
        arm.command(&tau).expect("in range");
        arm.advance(0.1);
    }
    assert!(distance(arm.points().ee, at_rest.ee) > 1e-3);
    arm.rest();
    assert_eq!(arm.points(), at_rest);
    assert_eq!(arm.pressures(), [0.0; 6]);
    assert_eq!(arm.commanded(), [0.0; 6]);
}

#[test]
fn chamber_lengths_give_webster_jones_configuration() {
    let d = 0.0288;
    let mut r = rng(1);
    for _ in 0..100 {
        let l: [f64; 3] =
            std::array::from_fn(|_| 0.22 * (1.0 + 0.47 * rand::RngExt::random::<f64>(&mut r)));
        let [length, bx, by] = kinematics::configuration(&l, d);
        let sum = l[0] + l[1] + l[2];
        let sq = l[0] * l[0] + l[1] * l[1] + l[2] * l[2];
        let cross = l[0] * l[1] + l[1] * l[2] + l[0] * l[2];
        let kappa = 2.0 * (sq - cross).sqrt() / (d * sum);
        let phi = (3f64.sqrt() * (l[1] - l[2])).atan2(l[1] + l[2] - 2.0 * l[0]);
        assert!((length - sum / 3.0).abs() < 1e-15);
        assert!((bx.hypot(by) - kappa * length).abs() < 1e-9);
        assert!((by.atan2(bx) - phi).abs() < 1e-9);
    }
    // One chamber at 47 %: θ_max ≈ 137°.
    let [_, bx, by] = kinematics::configuration(&[0.22 * 1.47, 0.22, 0.22], d);
    assert!((bx.hypot(by).to_degrees() - 137.0).abs() < 0.5);
}

#[test]
fn the_strain_curve_is_convex_and_ends_at_47_percent() {
    let p = PlantParams::default();
    assert_eq!(p.strain(0.0), 0.0);
    assert!((p.strain(MAX_KPA) - 0.47).abs() < 1e-12);
    let mut previous_slope = 0.0;
    for k in 1..=40 {
        let (a, b) = (10.0 * (k - 1) as f64, 10.0 * k as f64);
        let slope = p.strain(b) - p.strain(a);
        assert!(slope >= previous_slope);
        previous_slope = slope;
    }
    assert_eq!(p.strain(500.0), p.strain(MAX_KPA));
}
