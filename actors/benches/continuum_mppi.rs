//! The MPPI control step of the continuum system (K = 500 samples × H = 10 steps), with the
//! Jacobian dynamics (the paper's) and with full ANODE rollouts, on this machine's CPU.
//!
//! `cargo bench -p actors --bench continuum_mppi` prints a table. The ANODE is trained briefly
//! on a recorded demonstration first (its cost does not depend on how well it is trained, but
//! its Jacobian should be a robot's). Where `python3` can import torch, pytorch_mppi and
//! torchdiffeq (`CONTINUUM_PYTHON` names another interpreter), the same step — same network
//! sizes, same K, H, noise and cost, torchdiffeq's fixed-step ABM ("fixed_adams") — is timed
//! there too, in the same run, and the ratio printed.

use std::time::Instant;

use actors::continuum::demos::{OperatorParams, record};
use actors::continuum::model::{ForwardModel, ModelKind, ModelSpec};
use actors::continuum::mppi::{Dynamics, Mppi, MppiParams, Task};
use actors::continuum::robot::RobotParams;
use actors::continuum::seeded;
use actors::continuum::solver::Method;
use actors::continuum::train::{TrainConfig, train};

struct Timing {
    label: String,
    min_ms: f64,
    median_ms: f64,
    p90_ms: f64,
    runs: usize,
}

fn time_mppi(model: &mut ForwardModel, dynamics: Dynamics, runs: usize, label: &str) -> Timing {
    let robot = RobotParams::default();
    let mut mppi = Mppi::new(MppiParams {
        dynamics,
        ..MppiParams::default()
    });
    let mut rng = seeded(3);
    let reference = [[0.01, 0.005, 0.099]; 10];
    let task = Task {
        reference: &reference,
        obstacles: &[[0.02, 0.0, 0.1], [0.0, 0.02, 0.1]],
        affordance: None,
    };
    let (x, u, v) = ([0.0, 0.0, 0.1], [0.0005, 0.0, 0.0], [0.0; 3]);
    let mut times = Vec::with_capacity(runs);
    for k in 0..runs + 3 {
        let t0 = Instant::now();
        let out = mppi.step(
            model,
            &x,
            &u,
            &v,
            &task,
            (&robot.lower(), &robot.upper()),
            1.0 / 15.0,
            &mut rng,
        );
        let dt = t0.elapsed().as_secs_f64() * 1e3;
        assert!(out.iter().all(|v| v.is_finite()));
        if k >= 3 {
            times.push(dt);
        }
    }
    times.sort_by(f64::total_cmp);
    Timing {
        label: label.to_owned(),
        min_ms: times[0],
        median_ms: times[times.len() / 2],
        p90_ms: times[times.len() * 9 / 10],
        runs,
    }
}

const PYTHON_BENCH: &str = r#"
import time, warnings, torch, torch.nn as nn
warnings.filterwarnings("ignore")
from pytorch_mppi import MPPI
from torchdiffeq import odeint
torch.set_num_threads(int(__import__('os').environ.get('TORCH_THREADS', '1')))
torch.manual_seed(0)
K, H, P = 500, 10, 64
net = nn.Sequential(nn.Linear(3 + P + 3, 64), nn.ELU(), nn.Linear(64, 32), nn.ELU(),
                    nn.Linear(32, 16), nn.ELU(), nn.Linear(16, 3 + P))
class Field(nn.Module):
    def __init__(self): super().__init__(); self.u = None
    def forward(self, t, z): return net(torch.cat([z, self.u], 1))
field = Field()
t_span = torch.tensor([0.0, 1.0])
def anode(u):
    field.u = u
    z0 = torch.zeros(u.shape[0], 3 + P)
    return odeint(field, z0, t_span, method='fixed_adams', options={'step_size': 0.25})[-1][:, :3]
ref = torch.tensor([0.01, 0.005, 0.099]); obs = torch.tensor([[0.02, 0.0, 0.1], [0.0, 0.02, 0.1]])
dt = 1.0 / 15.0
def running_cost(state, action):
    x = state[:, :3]
    c = 200.0 * ((x - ref) * 1000.0).pow(2).sum(1)
    d = torch.cdist(x, obs)
    return c + 1e5 * (d < 0.01).float().sum(1)
def terminal(states, actions):
    return 400.0 * ((states[..., -1, :3] - ref) * 1000.0).pow(2).sum(-1)
J = torch.eye(3) * 10.0
def jac_dynamics(state, action):
    x, u = state[:, :3], state[:, 3:]
    u2 = u + action * dt
    return torch.cat([x + (u2 - u) @ J.T, u2], 1)
u0 = torch.tensor([0.0005, 0.0, 0.0])
def full_dynamics(state, action):
    u2 = state[:, 3:] + action * dt
    with torch.no_grad():
        x = anode(u2 * 300.0)
    return torch.cat([x, u2], 1)
def bench(dyn, runs):
    ctrl = MPPI(dyn, running_cost, 6, torch.eye(3) * 0.0004 ** 2, num_samples=K, horizon=H,
                lambda_=1.0, u_min=torch.full((3,), -0.002), u_max=torch.full((3,), 0.002),
                terminal_state_cost=terminal)
    s = torch.cat([torch.tensor([0.0, 0.0, 0.1]), u0])
    for _ in range(3): ctrl.command(s)
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter(); ctrl.command(s); ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort(); return ts[len(ts) // 2], ts[len(ts) * 9 // 10]
with torch.no_grad():
    a = bench(jac_dynamics, 50); b = bench(full_dynamics, 5)
print(f"torch {torch.__version__} threads {torch.get_num_threads()}")
print(f"jacobian {a[0]:.4f} {a[1]:.4f}")
print(f"full {b[0]:.4f} {b[1]:.4f}")
"#;

fn python_timings() -> Result<(String, [f64; 2], [f64; 2]), String> {
    let python = std::env::var("CONTINUUM_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = std::process::Command::new(&python)
        .arg("-c")
        .arg(PYTHON_BENCH)
        .output()
        .map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(err.lines().last().unwrap_or("failed").to_owned());
    }
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let row = |name: &str| -> Result<[f64; 2], String> {
        let line = text
            .lines()
            .find(|l| l.starts_with(name))
            .ok_or(format!("no `{name}` line"))?;
        let v: Vec<f64> = line
            .split_whitespace()
            .skip(1)
            .filter_map(|s| s.parse().ok())
            .collect();
        Ok([v[0], v[1]])
    };
    let version = text.lines().next().unwrap_or("torch ?").to_owned();
    Ok((version, row("jacobian")?, row("full")?))
}

/// Full ANODE rollouts with the model's batches on the GPU (the default `cuda` feature).
#[cfg(feature = "cuda")]
fn gpu_row(weights: &actors::continuum::model::Weights) -> Result<Timing, String> {
    let name = actors::continuum::gpu::probe().map_err(|e| e.to_string())?;
    let mut model = ForwardModel::with_cuda(weights).map_err(|e| e.to_string())?;
    let row = time_mppi(
        &mut model,
        Dynamics::Full,
        20,
        &format!("full ANODE rollouts (ABM4 × 4) on {name}"),
    );
    if model.on_gpu() {
        Ok(row)
    } else {
        Err("the GPU failed during the run (see the log)".into())
    }
}

#[cfg(not(feature = "cuda"))]
fn gpu_row(_: &actors::continuum::model::Weights) -> Result<Timing, String> {
    Err(
        "built without the `cuda` feature (it is on by default: drop `--no-default-features`)"
            .into(),
    )
}

fn main() {
    let robot = RobotParams::default();
    let mut rng = seeded(1);
    let samples = record(
        &robot,
        &OperatorParams::default(),
        2000,
        15.0,
        1e-4,
        &mut rng,
    );
    let config = TrainConfig {
        iterations: 300,
        ..TrainConfig::default()
    };
    let mut rows = Vec::new();
    let mut anode_models = Vec::new();
    let mut anode_weights = Vec::new();
    for (method, steps) in [(Method::Abm4, 4), (Method::Rk4, 2)] {
        let spec = ModelSpec {
            method,
            steps,
            ..ModelSpec::paper(ModelKind::Anode)
        };
        let (weights, _) =
            train(&spec, &samples, &config, &mut rng, 1, |_, _, _| {}).expect("training");
        anode_models.push((spec, ForwardModel::new(&weights).expect("weights")));
        anode_weights.push(weights);
    }
    let (spec, model) = &mut anode_models[0];
    let evals = model.evaluations_per_row();
    rows.push(time_mppi(
        model,
        Dynamics::Jacobian,
        200,
        "Jacobian dynamics (ANODE FD Jacobian)",
    ));
    rows.push(time_mppi(
        model,
        Dynamics::Full,
        20,
        &format!(
            "full ANODE rollouts ({} × {}, {evals} field evaluations per rollout step)",
            spec.method.name(),
            spec.steps
        ),
    ));
    let (spec, model) = &mut anode_models[1];
    let evals = model.evaluations_per_row();
    rows.push(time_mppi(
        model,
        Dynamics::Full,
        20,
        &format!(
            "full ANODE rollouts ({} × {}, {evals} field evaluations per rollout step)",
            spec.method.name(),
            spec.steps
        ),
    ));
    let gpu = gpu_row(&anode_weights[0]);
    // Raw batched inference: one call over all K rows of one horizon step.
    let (_, model) = &mut anode_models[0];
    let u: Vec<f32> = (0..500 * 3)
        .map(|k| 0.002 * ((k as f32) * 0.37).sin())
        .collect();
    let x = vec![0.0f32; u.len()];
    let mut out = vec![0.0f32; u.len()];
    model.predict(&x, &u, &mut out);
    // The fastest of 50 calls: the machine is shared, and the least disturbed call is the one
    // that shows what the code costs.
    let per_call = (0..50)
        .map(|_| {
            let t0 = Instant::now();
            model.predict(&x, &u, &mut out);
            t0.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    let macs = 500.0
        * model.evaluations_per_row() as f64
        * ModelSpec::paper(ModelKind::Anode).shape().macs() as f64;
    let inference = format!(
        "ANODE batched inference: 500 rows × {} evaluations in {:.3} ms, fastest of 50 calls ({:.1} GMAC/s)",
        model.evaluations_per_row(),
        per_call * 1e3,
        macs / per_call * 1e-9
    );
    println!(
        "MPPI control step, K = 500 samples × H = 10 steps, one thread (goals: ≤ 2 ms Jacobian, ≤ 20 ms full)\n"
    );
    println!(
        "| dynamics | fastest (ms) | median (ms) | p90 (ms) | runs |\n|---|---:|---:|---:|---:|"
    );
    for r in &rows {
        println!(
            "| {} | {:.3} | {:.3} | {:.3} | {} |",
            r.label, r.min_ms, r.median_ms, r.p90_ms, r.runs
        );
    }
    match gpu {
        Ok(r) => println!(
            "| {} | {:.3} | {:.3} | {:.3} | {} |",
            r.label, r.min_ms, r.median_ms, r.p90_ms, r.runs
        ),
        Err(e) => println!("\nGPU rollouts skipped: {e}"),
    }
    println!("\n{inference}");
    match python_timings() {
        Ok((version, jac, full)) => {
            println!(
                "\nSame step in PyTorch ({version}; pytorch_mppi, torchdiffeq fixed_adams, step 0.25, CPU):\n"
            );
            println!(
                "| dynamics | PyTorch median (ms) | ours (ms) | PyTorch / ours |\n|---|---:|---:|---:|"
            );
            for (name, py, ours) in [
                ("Jacobian", jac, &rows[0]),
                ("full ANODE rollouts (ABM4 × 4)", full, &rows[1]),
            ] {
                println!(
                    "| {name} | {:.3} | {:.3} | {:.1} |",
                    py[0],
                    ours.median_ms,
                    py[0] / ours.median_ms
                );
            }
        }
        Err(e) => println!("\nPyTorch comparison skipped: {e}"),
    }
}
