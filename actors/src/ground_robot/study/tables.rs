//! The study's tables: each data set's eight methods beside the paper's numbers, the paper's
//! ranking claims with verdicts computed from the measured numbers (never typed in), and the
//! closed-loop laps (not in the paper).

use std::fmt::Write;

use super::StudyParams;
use crate::ground_robot::msgs::{METHODS, TrainResult};

/// The paper's tables 1 and 2: per method, training accuracy (%), training RMSE, test
/// accuracy (%), test RMSE.
pub const PAPER: [[[f64; 4]; 8]; 2] = [
    [
        [82.44, 0.7290, 71.90, 1.2538],
        [82.13, 0.8213, 56.85, 1.9686],
        [65.06, 1.6753, 49.64, 2.7885],
        [81.42, 0.9470, 59.62, 1.7454],
        [69.29, 1.3648, 63.69, 1.9417],
        [61.26, 1.8906, 58.20, 1.7970],
        [69.50, 1.4305, 58.70, 2.1268],
        [91.90, 0.4472, 66.33, 1.6396],
    ],
    [
        [81.21, 0.5628, 71.09, 0.8626],
        [82.81, 0.4627, 68.81, 1.1724],
        [61.60, 1.8553, 62.70, 1.7786],
        [81.39, 0.9852, 67.01, 1.3037],
        [69.31, 1.3589, 66.15, 1.4095],
        [63.80, 1.7226, 61.44, 1.7557],
        [69.53, 1.4070, 62.60, 1.6112],
        [90.20, 0.5089, 64.31, 1.7685],
    ],
];

/// One closed-loop episode of the learned policy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LapResult {
    /// Laps completed.
    pub laps: u64,
    /// Laps asked for.
    pub asked: u64,
    /// It hit a wall.
    pub collided: bool,
    /// Distance over time, m/s.
    pub mean_speed: f64,
}

/// The measured `[train acc %, train RMSE, test acc %, test RMSE]` per method (`None` where a
/// method failed).
fn measured(scores: &[Option<TrainResult>]) -> Vec<Option<[f64; 4]>> {
    scores
        .iter()
        .map(|r| {
            r.filter(|r| r.ok == 1)
                .map(|r| [100.0 * r.train[0], r.train[1], 100.0 * r.test[0], r.test[1]])
        })
        .collect()
}

fn verdict(ok: Option<bool>) -> &'static str {
    match ok {
        Some(true) => "holds",
        Some(false) => "does not hold",
        None => "undecided (a method failed)",
    }
}

/// The index of the best (largest, or smallest with `min`) value of column `col`.
fn best(m: &[Option<[f64; 4]>], col: usize, min: bool) -> Option<usize> {
    let vals: Option<Vec<f64>> = m.iter().map(|r| r.map(|r| r[col])).collect();
    let vals = vals?;
    let mut k = 0;
    for (i, v) in vals.iter().enumerate() {
        if (min && *v < vals[k]) || (!min && *v > vals[k]) {
            k = i;
        }
    }
    Some(k)
}

/// The ranking claims for one data set, as `(claim, verdict)` lines.
pub fn claims(set: usize, m: &[Option<[f64; 4]>]) -> Vec<(String, Option<bool>)> {
    const PROPOSED: usize = 0;
    const CONV: usize = 1;
    const LSTM: usize = 2;
    const TREE: usize = 5;
    const GP: usize = 7;
    let mut v = vec![
        (
            "ConvNet + LSTM has the best test accuracy".to_owned(),
            best(m, 2, false).map(|k| k == PROPOSED),
        ),
        (
            "ConvNet + LSTM has the best test RMSE".to_owned(),
            best(m, 3, true).map(|k| k == PROPOSED),
        ),
        (
            "the ConvNet alone matches it in training (within 3 points) but loses on test"
                .to_owned(),
            m[PROPOSED]
                .zip(m[CONV])
                .map(|(p, c)| (p[0] - c[0]).abs() <= 3.0 && c[2] < p[2]),
        ),
        (
            "the LSTM alone has the worst test RMSE".to_owned(),
            best(m, 3, false).map(|k| k == LSTM),
        ),
    ];
    if set == 0 {
        v.push((
            "the LSTM alone has the worst test accuracy".to_owned(),
            best(m, 2, true).map(|k| k == LSTM),
        ));
    } else {
        v.push((
            "the decision tree's test accuracy is below the LSTM alone's".to_owned(),
            m[TREE].zip(m[LSTM]).map(|(t, l)| t[2] < l[2]),
        ));
    }
    v.push((
        "the Gaussian process has the best training accuracy".to_owned(),
        best(m, 0, false).map(|k| k == GP),
    ));
    let gaps: Option<Vec<f64>> = m.iter().map(|r| r.map(|r| r[0] - r[2])).collect();
    v.push((
        "the Gaussian process's train–test gap is among the three largest".to_owned(),
        gaps.map(|g| g.iter().filter(|x| **x > g[GP]).count() < 3),
    ));
    v
}

/// The tables as printed.
pub fn render(
    p: &StudyParams,
    scores: &[Vec<Option<TrainResult>>],
    laps: &[Vec<LapResult>],
    drive_collisions: usize,
) -> String {
    let mut s = String::new();
    for (set, sc) in scores.iter().enumerate() {
        let m = measured(sc);
        let n = sc.iter().flatten().next().map_or([0, 0], |r| r.scans);
        let _ = writeln!(
            s,
            "\n== Data set {} (track {}): {} training scans ({} drives), {} test scans ({} drives)",
            set + 1,
            set + 1,
            n[0],
            p.train_runs,
            n[1],
            p.test_runs
        );
        let _ = writeln!(
            s,
            "{:<18} | {:>21} | {:>21} || {:>21} | {:>21}",
            "", "training: measured", "paper", "test: measured", "paper"
        );
        let _ = writeln!(
            s,
            "{:<18} | {:>9} {:>11} | {:>9} {:>11} || {:>9} {:>11} | {:>9} {:>11}",
            "method",
            "accuracy",
            "RMSE",
            "accuracy",
            "RMSE",
            "accuracy",
            "RMSE",
            "accuracy",
            "RMSE"
        );
        for (k, name) in METHODS.iter().enumerate() {
            let paper = PAPER[set.min(1)][k];
            let cells = match m[k] {
                Some(r) => format!(
                    "{:>8.2}% {:>11.4} | {:>8.2}% {:>11.4} || {:>8.2}% {:>11.4}",
                    r[0], r[1], paper[0], paper[1], r[2], r[3]
                ),
                None => format!(
                    "{:>9} {:>11} | {:>8.2}% {:>11.4} || {:>9} {:>11}",
                    "failed", "", paper[0], paper[1], "failed", ""
                ),
            };
            let fitted = sc[k].map_or(0, |r| r.fitted);
            let _ = writeln!(
                s,
                "{name:<18} | {cells} | {:>8.2}% {:>11.4}   (fitted on {fitted} scans)",
                paper[2], paper[3]
            );
        }
        let _ = writeln!(s, "The paper's ranking, on these numbers:");
        for (claim, ok) in claims(set, &m) {
            let _ = writeln!(s, "  - {claim}: {}", verdict(ok));
        }
    }
    let _ = writeln!(
        s,
        "\n== Closed-loop laps of the learned policy (not in the paper; {} laps asked per episode)",
        p.test_laps
    );
    let _ = writeln!(
        s,
        "{:<8} | {:>8} | {:>14} | {:>10} | {:>16}",
        "track", "episodes", "all laps, no hit", "collisions", "mean speed, m/s"
    );
    for (t, l) in laps.iter().enumerate() {
        let n = l.len();
        let clean = l
            .iter()
            .filter(|r| !r.collided && r.laps >= r.asked)
            .count();
        let hits = l.iter().filter(|r| r.collided).count();
        let speed = if n == 0 {
            0.0
        } else {
            l.iter().map(|r| r.mean_speed).sum::<f64>() / n as f64
        };
        let _ = writeln!(
            s,
            "{:<8} | {n:>8} | {clean:>14} | {hits:>10} | {speed:>16.2}",
            t + 1
        );
    }
    if drive_collisions > 0 {
        let _ = writeln!(
            s,
            "The driver hit a wall in {drive_collisions} recorded drives (kept in the data)."
        );
    }
    s
}
