//! How good is each forward model of the continuum study, and how good could any model be?
//!
//! Records demonstrations as the study does (9100 samples at 15 Hz, rods within ±3 mm, camera
//! noise 0.1 mm), trains the ANODE and the NODE (the same 25 points), the MLP and the NARX (all
//! of them) with the study's settings, and compares each with the robot's exact kinematics:
//!
//! - **fit**: RMS tip error over a 5 × 5 × 5 grid of rod inputs filling the demonstration box
//!   (±3 mm) and its inner two thirds (±2 mm, where the seen eight lies);
//! - **Jacobian**: mean relative (Frobenius) error of `∂x/∂u` on those grids and along the unseen
//!   eight, and the mean ratio of the model's `∂z/∂q₀` to the true one along the unseen eight;
//! - **open loop**: the controller's J⁺ law on the seen eight, noise-free, with each model and
//!   with the exact kinematics, whose error is the floor of the law itself (motor lag, play,
//!   damping): no model can track the seen eight open loop better than that row.
//!
//! ```sh
//! cargo run --release -p actors --example continuum_models            # seed 1
//! cargo run --release -p actors --example continuum_models -- --seed 2
//! ```

use actors::continuum::controller::DEFAULT_OPEN_LOOP_DAMPING;
use actors::continuum::demos::{OperatorParams, record};
use actors::continuum::model::{ForwardModel, ModelKind, ModelSpec};
use actors::continuum::mppi::{MppiParams, open_loop_step};
use actors::continuum::paths::{Scenario, reach};
use actors::continuum::robot::{Actuators, RobotParams, V3, tip};
use actors::continuum::seeded;
use actors::continuum::train::{Draws, TrainConfig, train};

/// A forward model as the controller sees it: tip from (last tip, rods).
type Kinematics<'a> = dyn FnMut(&V3, &V3) -> V3 + 'a;

/// `∂x/∂u` by central differences of `h`.
fn jacobian(fk: &mut Kinematics, x: &V3, u: &V3, h: f64) -> [[f64; 3]; 3] {
    let mut j = [[0.0; 3]; 3];
    for c in 0..3 {
        let (mut up, mut down) = (*u, *u);
        up[c] += h;
        down[c] -= h;
        let (a, b) = (fk(x, &up), fk(x, &down));
        for r in 0..3 {
            j[r][c] = (a[r] - b[r]) / (2.0 * h);
        }
    }
    j
}

fn relative_error(model: &[[f64; 3]; 3], truth: &[[f64; 3]; 3]) -> f64 {
    let (mut d, mut s) = (0.0, 0.0);
    for r in 0..3 {
        for c in 0..3 {
            d += (model[r][c] - truth[r][c]).powi(2);
            s += truth[r][c].powi(2);
        }
    }
    (d / s).sqrt()
}

/// Fit RMS (m) and mean relative Jacobian error over a grid of rods within `±half`.
fn grid_fit(robot: &RobotParams, fk: &mut Kinematics, half: f64, fd: f64) -> (f64, f64) {
    let mut exact = |_: &V3, u: &V3| tip(robot, u);
    let m = 5;
    let at = |k: usize| -half + 2.0 * half * k as f64 / (m - 1) as f64;
    let (mut sq, mut jac_err, mut n) = (0.0, 0.0, 0.0);
    for a in 0..m {
        for b in 0..m {
            for c in 0..m {
                let u = [at(a), at(b), at(c)];
                let x = tip(robot, &u);
                let p = fk(&x, &u);
                sq += (0..3).map(|i| (p[i] - x[i]).powi(2)).sum::<f64>();
                let truth = jacobian(&mut exact, &x, &u, 1e-5);
                jac_err += relative_error(&jacobian(fk, &x, &u, fd), &truth);
                n += 1.0;
            }
        }
    }
    ((sq / n).sqrt(), jac_err / n)
}

/// Mean relative Jacobian error and mean `∂z/∂q₀` ratio along the unseen eight.
fn unseen_jacobian(robot: &RobotParams, fk: &mut Kinematics, fd: f64) -> (f64, f64) {
    let mut exact = |_: &V3, u: &V3| tip(robot, u);
    let sc = Scenario::UnseenEight;
    let n = 24;
    let (mut err, mut ratio) = (0.0, 0.0);
    for k in 0..n {
        let x = sc.reference(0, sc.lead_in_s() + sc.duration_s() * k as f64 / n as f64);
        let (u, _) = reach(robot, &x);
        let truth = jacobian(&mut exact, &x, &u, 1e-5);
        let model = jacobian(fk, &x, &u, fd);
        err += relative_error(&model, &truth) / n as f64;
        ratio += model[2][0] / truth[2][0] / n as f64;
    }
    (err, ratio)
}

/// The controller's open-loop law on the noise-free plant: RMSE per axis (m) after the lead-in.
fn open_loop(robot: &RobotParams, sc: Scenario, fk: &mut Kinematics, p: &MppiParams) -> V3 {
    let dt = 1.0 / 15.0;
    let bound = p.velocity_bound_m_s * dt;
    let mut plant = Actuators::rest();
    let mut u = [0.0; 3];
    let mut estimate = tip(robot, &u);
    let (mut sq, mut n) = ([0.0; 3], 0.0);
    let steps = ((sc.lead_in_s() + sc.duration_s()) / dt) as usize;
    for k in 0..steps {
        let t = k as f64 * dt;
        let next = sc.reference(0, t + dt);
        let from = if t < sc.lead_in_s() {
            estimate
        } else {
            sc.reference(0, t)
        };
        let e: V3 = std::array::from_fn(|i| next[i] - from[i]);
        let jac = jacobian(fk, &estimate, &u, p.jacobian_step_m);
        if let Some(du) = open_loop_step(&jac, &e, DEFAULT_OPEN_LOOP_DAMPING, bound) {
            u = robot.clamp(&std::array::from_fn(|i| u[i] + du[i]));
        }
        estimate = fk(&estimate, &u);
        for _ in 0..10 {
            plant.step(robot, &u, dt / 10.0);
        }
        if t + dt >= sc.lead_in_s() {
            let x = tip(robot, &plant.rod);
            for i in 0..3 {
                sq[i] += (x[i] - next[i]).powi(2);
            }
            n += 1.0;
        }
    }
    sq.map(|s| (s / n).sqrt())
}

fn mm(v: f64) -> String {
    format!("{:.3}", v * 1e3)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seed = match args.as_slice() {
        [] => 1,
        [flag, n] if flag == "--seed" => match n.parse() {
            Ok(n) => n,
            Err(_) => return eprintln!("--seed takes a whole number, not {n:?}"),
        },
        _ => return eprintln!("usage: continuum_models [--seed N]"),
    };
    let robot = RobotParams::default();
    let mppi = MppiParams::default();
    let mut rng = seeded(seed);
    let demos = record(
        &robot,
        &OperatorParams::default(),
        9100,
        15.0,
        1e-4,
        &mut rng,
    );
    eprintln!("recorded {} samples (seed {seed}); training…", demos.len());
    println!(
        "| model | fit ±3 mm (mm) | fit ±2 mm (mm) | J error ±3 | J error ±2 | J error unseen | ∂z/∂q₀ unseen | open loop seen x̃ ỹ z̃ (mm) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---|");
    let row = |name: &str, fk: &mut Kinematics| {
        let fd = mppi.jacobian_step_m;
        let (fit3, j3) = grid_fit(&robot, fk, 0.003, fd);
        let (fit2, j2) = grid_fit(&robot, fk, 0.002, fd);
        let (ju, ratio) = unseen_jacobian(&robot, fk, fd);
        let ol = open_loop(&robot, Scenario::SeenEight, fk, &mppi);
        println!(
            "| {name} | {} | {} | {j3:.3} | {j2:.3} | {ju:.3} | {ratio:.2} | {} {} {} |",
            mm(fit3),
            mm(fit2),
            mm(ol[0]),
            mm(ol[1]),
            mm(ol[2])
        );
    };
    row("exact kinematics", &mut |_: &V3, u: &V3| tip(&robot, u));
    // As the study's trainer: the NODE starts from the ANODE's random state (the same points).
    let mut draws = Draws::default();
    for kind in [
        ModelKind::Anode,
        ModelKind::Mlp,
        ModelKind::Narx,
        ModelKind::Node,
    ] {
        // The study's settings (topology/continuum.yaml).
        let config = TrainConfig {
            iterations: if kind.is_flow() { 9000 } else { 6000 },
            ..TrainConfig::default()
        };
        let started = std::time::Instant::now();
        let mut private = draws.private(kind, &rng);
        let trained = train(
            &ModelSpec::paper(kind),
            &demos,
            &config,
            private.as_mut().unwrap_or(&mut rng),
            1,
            |_, _, _| {},
        );
        let (weights, report) = match trained {
            Ok(t) => t,
            Err(e) => return eprintln!("{}: training failed: {e}", kind.name()),
        };
        eprintln!(
            "{}: {} fitted, {} held out, {} steps in {:.1} s, held-out RMSE {} mm",
            kind.name(),
            report.samples.0,
            report.samples.1,
            report.iterations,
            started.elapsed().as_secs_f64(),
            mm(report.validation_rmse_m)
        );
        let mut model = match ForwardModel::new(&weights) {
            Ok(m) => m,
            Err(e) => return eprintln!("{}: {e}", kind.name()),
        };
        row(kind.name(), &mut |x: &V3, u: &V3| model.predict_one(x, u));
    }
}
