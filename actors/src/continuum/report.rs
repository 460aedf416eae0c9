//! The study's tables, shaped like the paper's Tables 1–3, with the paper's numbers beside ours.
//!
//! Per axis: static targets report the steady-state error (mean |e| over the last
//! [`STEADY_WINDOW_S`]), its standard deviation over that window and the settling time (after
//! which |e| stays under [`SETTLE_BAND_M`]), averaged over the targets; trajectories report the
//! RMSE and the standard deviation of the error over the scored part of every trial. A row
//! whose error norm exceeds [`LOST_M`] is marked *lost* (the paper's "–": the robot became
//! uncontrollable).

use std::fmt::Write;

use nalgebra::Vector3;

use super::robot::V3;

/// Window of the steady-state error, s.
pub const STEADY_WINDOW_S: f64 = 3.0;
/// Band of the settling time, m.
pub const SETTLE_BAND_M: f64 = 0.001;
/// RMSE norm beyond which a run counts as lost, m.
pub const LOST_M: f64 = 0.01;

/// One scored episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeRecord {
    /// Time since the scored part began, s, per sample.
    pub times: Vec<f64>,
    /// Tip error (true tip − reference), m, per sample.
    pub errors: Vec<V3>,
    /// Smallest distance to an obstacle, m (infinite without obstacles).
    pub clearance_m: f64,
    /// Samples closer to an obstacle than its radius.
    pub violations: usize,
}

impl EpisodeRecord {
    /// RMS of each axis.
    pub fn rmse(&self) -> V3 {
        rms(self.errors.iter())
    }

    /// Steady-state error, its σ, and the settling time per axis.
    pub fn steady_state(&self) -> (V3, V3, V3) {
        let end = self.times.last().copied().unwrap_or(0.0);
        let tail: Vec<&V3> = self
            .times
            .iter()
            .zip(&self.errors)
            .filter(|(t, _)| **t >= end - STEADY_WINDOW_S)
            .map(|(_, e)| e)
            .collect();
        let n = tail.len().max(1) as f64;
        let sse: V3 = std::array::from_fn(|i| tail.iter().map(|e| e[i].abs()).sum::<f64>() / n);
        let sigma = std_dev(tail.iter().copied());
        let settle: V3 = std::array::from_fn(|i| {
            let last_out = self
                .errors
                .iter()
                .rposition(|e| e[i].abs() >= SETTLE_BAND_M);
            match last_out {
                None => 0.0,
                Some(k) => self.times.get(k + 1).copied().unwrap_or(end),
            }
        });
        (sse, sigma, settle)
    }
}

fn rms<'a>(errors: impl Iterator<Item = &'a V3>) -> V3 {
    let (mut s, mut n) = ([0.0; 3], 0usize);
    for e in errors {
        for i in 0..3 {
            s[i] += e[i] * e[i];
        }
        n += 1;
    }
    s.map(|v| (v / n.max(1) as f64).sqrt())
}

fn std_dev<'a>(errors: impl Iterator<Item = &'a V3> + Clone) -> V3 {
    let n = errors.clone().count().max(1) as f64;
    let mut mean = [0.0; 3];
    for e in errors.clone() {
        for i in 0..3 {
            mean[i] += e[i] / n;
        }
    }
    let mut var = [0.0; 3];
    for e in errors {
        for i in 0..3 {
            var[i] += (e[i] - mean[i]).powi(2) / n;
        }
    }
    var.map(f64::sqrt)
}

/// Which table a set belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Table {
    /// Table 1: static targets.
    Static,
    /// Table 2: trajectory tracking.
    Tracking,
    /// Obstacle avoidance (the paper's Fig. 4, no table).
    Obstacles,
    /// Table 3: the ablation.
    Ablation,
}

/// The episodes of one experiment set.
#[derive(Clone, Debug, PartialEq)]
pub struct SetResult {
    /// Row label.
    pub label: String,
    /// Which table.
    pub table: Table,
    /// Ablation: seen (true) or unseen.
    pub seen: bool,
    /// The episodes.
    pub episodes: Vec<EpisodeRecord>,
    /// Mean decision time, ms (from the run's metrics).
    pub decision_ms: f64,
}

impl SetResult {
    /// RMSE and σ over all episodes' samples.
    pub fn tracking(&self) -> (V3, V3) {
        let all = self.episodes.iter().flat_map(|e| e.errors.iter());
        (rms(all.clone()), std_dev(all))
    }
}

fn mm(v: f64) -> String {
    format!("{:.3}", v * 1e3)
}

fn cells(ours: &V3, paper: Option<&[f64; 3]>, scale: fn(f64) -> String) -> String {
    (0..3)
        .map(|i| match paper {
            Some(p) => format!("{} ({:.2})", scale(ours[i]), p[i]),
            None => scale(ours[i]),
        })
        .collect::<Vec<_>>()
        .join(" | ")
}

/// The paper's Table 2 rows: RMSE and σ (mm).
fn paper_tracking(label: &str) -> Option<([f64; 3], [f64; 3])> {
    Some(match label {
        "Square" => ([2.40, 2.60, 2.50], [1.40, 1.50, 1.30]),
        "Circle" => ([2.80, 3.20, 3.10], [0.51, 1.50, 1.50]),
        "Triangle" => ([1.10, 1.10, 1.60], [0.90, 0.90, 1.50]),
        "Eight" => ([2.00, 2.10, 2.50], [0.50, 0.50, 1.50]),
        "Helix" => ([1.10, 1.10, 1.80], [0.52, 1.50, 0.61]),
        _ => return None,
    })
}

/// The paper's Table 3 rows: RMSE and σ (mm); `None` inside: the paper's "–".
fn paper_ablation(label: &str, seen: bool) -> Option<Option<([f64; 3], [f64; 3])>> {
    Some(Some(match (label, seen) {
        ("MLP-C", true) => ([0.531, 0.548, 0.570], [0.531, 0.548, 0.869]),
        ("MLP-O", true) => ([0.572, 0.563, 0.702], [0.557, 0.543, 0.494]),
        ("RNN-C", true) => ([0.542, 0.537, 5.100], [0.541, 0.537, 0.498]),
        ("RNN-O", true) => ([0.576, 0.546, 5.000], [0.544, 0.540, 0.419]),
        ("ANODE-C", true) => ([0.105, 0.127, 0.116], [0.105, 0.127, 0.116]),
        ("ANODE-O", true) => ([0.198, 0.177, 0.122], [0.198, 0.177, 0.121]),
        ("ANODE-C", false) => ([0.256, 0.164, 0.157], [0.256, 0.164, 0.157]),
        ("ANODE-O", false) => ([5.600, 3.100, 4.900], [4.700, 1.800, 2.900]),
        (l, false) if l.starts_with("MLP") || l.starts_with("RNN") => return Some(None),
        _ => return None,
    }))
}

/// Every table, as Markdown.
pub fn tables(sets: &[SetResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Continuum study (simulated) — the paper's numbers in parentheses; errors in mm\n"
    );
    let statics: Vec<&SetResult> = sets
        .iter()
        .filter(|r| r.table == Table::Static && !r.episodes.is_empty())
        .collect();
    if !statics.is_empty() {
        let eps: Vec<&EpisodeRecord> = statics.iter().flat_map(|r| &r.episodes).collect();
        let n = eps.len() as f64;
        let (mut sse, mut sig, mut st) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        for e in &eps {
            let (a, b, c) = e.steady_state();
            for i in 0..3 {
                sse[i] += a[i] / n;
                sig[i] += b[i] / n;
                st[i] += c[i] / n;
            }
        }
        let _ = writeln!(
            s,
            "Table 1: static target tracking ({} targets, ANODE + MPPI)\n",
            eps.len()
        );
        let _ = writeln!(
            s,
            "| axis | SSE (mm) | σ (mm) | ST (s) |\n|---|---:|---:|---:|"
        );
        let paper = [[0.82, 0.68, 5.72], [0.71, 0.58, 4.21], [0.37, 0.32, 3.82]];
        for (i, axis) in ["x̃", "ỹ", "z̃"].iter().enumerate() {
            let _ = writeln!(
                s,
                "| {axis} | {} ({:.2}) | {} ({:.2}) | {:.2} ({:.2}) |",
                mm(sse[i]),
                paper[i][0],
                mm(sig[i]),
                paper[i][1],
                st[i],
                paper[i][2]
            );
        }
        let _ = writeln!(s);
    }
    let header = "| | RMSE x̃ | RMSE ỹ | RMSE z̃ | σ x̃ | σ ỹ | σ z̃ | trials | decision (ms) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|";
    let tracking: Vec<&SetResult> = sets
        .iter()
        .filter(|r| r.table == Table::Tracking && !r.episodes.is_empty())
        .collect();
    if !tracking.is_empty() {
        let _ = writeln!(s, "Table 2: trajectory tracking (ANODE + MPPI)\n\n{header}");
        for r in tracking {
            let (rmse, sigma) = r.tracking();
            let p = paper_tracking(&r.label);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.3} |",
                r.label,
                cells(&rmse, p.as_ref().map(|p| &p.0), mm),
                cells(&sigma, p.as_ref().map(|p| &p.1), mm),
                r.episodes.len(),
                r.decision_ms
            );
        }
        let _ = writeln!(s);
    }
    let obstacles: Vec<&SetResult> = sets
        .iter()
        .filter(|r| r.table == Table::Obstacles && !r.episodes.is_empty())
        .collect();
    if !obstacles.is_empty() {
        let _ = writeln!(
            s,
            "Obstacle avoidance: helix near the workspace border, two obstacles (clearance 10 mm)\n\n| | RMSE x̃ | RMSE ỹ | RMSE z̃ | min clearance (mm) | samples inside 10 mm | trials |\n|---|---:|---:|---:|---:|---:|---:|"
        );
        for r in obstacles {
            let (rmse, _) = r.tracking();
            let clearance = r
                .episodes
                .iter()
                .map(|e| e.clearance_m)
                .fold(f64::INFINITY, f64::min);
            let inside: usize = r.episodes.iter().map(|e| e.violations).sum();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} |",
                r.label,
                cells(&rmse, None, mm),
                mm(clearance),
                inside,
                r.episodes.len()
            );
        }
        let _ = writeln!(s);
    }
    let ablation: Vec<&SetResult> = sets
        .iter()
        .filter(|r| r.table == Table::Ablation && !r.episodes.is_empty())
        .collect();
    if !ablation.is_empty() {
        let node = if ablation.iter().any(|r| r.label.starts_with("NODE")) {
            "; NODE = the ANODE without augmented dimensions (appendix §6, no table in the paper)"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "Table 3: ablation — seen (x–y eight in the demonstration space) / unseen (3-D eight over the feasible space); -C closed loop (MPPI), -O open loop (J⁺); RNN = NARX{node}\n\n| | {}",
            &header[4..]
        );
        for seen in [true, false] {
            for r in ablation.iter().filter(|r| r.seen == seen) {
                let (rmse, sigma) = r.tracking();
                let paper = paper_ablation(&r.label, seen);
                let lost = if Vector3::from(rmse).norm() > LOST_M {
                    " **lost**"
                } else {
                    ""
                };
                let (pr, ps) = match paper {
                    Some(Some((a, b))) => (Some(a), Some(b)),
                    _ => (None, None),
                };
                let dash = if matches!(paper, Some(None)) {
                    " (paper: –)"
                } else {
                    ""
                };
                let _ = writeln!(
                    s,
                    "| {} {}{lost}{dash} | {} | {} | {} | {:.3} |",
                    if seen { "seen" } else { "unseen" },
                    r.label,
                    cells(&rmse, pr.as_ref(), mm),
                    cells(&sigma, ps.as_ref(), mm),
                    r.episodes.len(),
                    r.decision_ms
                );
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_state_and_settling_are_measured_per_axis() {
        let times: Vec<f64> = (0..150).map(|k| k as f64 * 0.1).collect();
        let errors: Vec<V3> = times
            .iter()
            .map(|t| {
                if *t < 4.0 {
                    [0.005, -0.002, 0.0]
                } else {
                    [0.0005, -0.0002, 0.0]
                }
            })
            .collect();
        let e = EpisodeRecord {
            times,
            errors,
            clearance_m: f64::INFINITY,
            violations: 0,
        };
        let (sse, sigma, st) = e.steady_state();
        assert!((sse[0] - 0.0005).abs() < 1e-12 && (sse[1] - 0.0002).abs() < 1e-12);
        assert!(sigma[0] < 1e-12);
        assert!((st[0] - 4.0).abs() < 1e-9 && (st[1] - 4.0).abs() < 1e-9 && st[2] == 0.0);
        let set = SetResult {
            label: "Circle".into(),
            table: Table::Tracking,
            seen: true,
            episodes: vec![e],
            decision_ms: 1.0,
        };
        let t = tables(&[set]);
        assert!(t.contains("| Circle | "), "{t}");
        assert!(t.contains("(2.80)"), "{t}");
    }
}
