//! The study's summary table, shaped like the paper's Table 1, next to the paper's numbers.

use std::fmt::Write;

/// Outcome of one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeResult {
    /// Start corner 1..=4.
    pub corner: u64,
    /// Reached the goal.
    pub success: bool,
    /// Decisions taken.
    pub steps: u64,
    /// Simulated motion time plus measured decision time, s.
    pub time: f64,
    /// Measured decision (compute) time alone, s.
    pub compute: f64,
}

/// Episodes of one set (controller × noise).
#[derive(Clone, Debug, PartialEq)]
pub struct SetResult {
    /// Row label, e.g. `CDL`.
    pub label: String,
    /// Noise scale w.
    pub noise: f64,
    /// What the paper reports for this row, if it does: (success %, steps, time, time per step).
    pub paper: Option<(f64, f64, f64, f64)>,
    /// The episodes.
    pub episodes: Vec<EpisodeResult>,
}

impl SetResult {
    /// Success rate in percent.
    pub fn success_rate(&self) -> f64 {
        if self.episodes.is_empty() {
            return 0.0;
        }
        100.0 * self.episodes.iter().filter(|e| e.success).count() as f64
            / self.episodes.len() as f64
    }

    fn successes(&self) -> impl Iterator<Item = &EpisodeResult> {
        self.episodes.iter().filter(|e| e.success)
    }

    fn mean(&self, f: impl Fn(&EpisodeResult) -> f64) -> f64 {
        let v: Vec<f64> = self.successes().map(f).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    }

    /// Mean steps of the successful episodes.
    pub fn mean_steps(&self) -> f64 {
        self.mean(|e| e.steps as f64)
    }

    /// Success per corner `(corner, successes, episodes)`.
    pub fn per_corner(&self) -> Vec<(u64, usize, usize)> {
        (1..=4)
            .map(|c| {
                let of: Vec<_> = self.episodes.iter().filter(|e| e.corner == c).collect();
                (c, of.iter().filter(|e| e.success).count(), of.len())
            })
            .filter(|(_, _, n)| *n > 0)
            .collect()
    }
}

/// The paper's Table 1 (test trajectories) and its BSP rows (training trajectories).
pub fn paper_row(label: &str, noise: f64) -> Option<(f64, f64, f64, f64)> {
    let noisy = noise > 0.0;
    match (label, noisy) {
        ("CDL", false) => Some((100.0, 18.25, 6.98, 0.38)),
        ("MDL", false) => Some((100.0, 19.45, 7.53, 0.39)),
        ("CDL", true) => Some((100.0, 37.1, 14.66, 0.39)),
        ("MDL", true) => Some((100.0, 31.7, 12.33, 0.38)),
        ("BSP (training)", false) => Some((f64::NAN, 15.74, 73.83, 5.29)),
        ("BSP (training)", true) => Some((f64::NAN, 13.91, 91.08, 8.55)),
        _ if label.starts_with("MDL") => Some((100.0, f64::NAN, f64::NAN, f64::NAN)),
        _ => None,
    }
}

fn cell(ours: f64, paper: Option<f64>, digits: usize) -> String {
    let ours = if ours.is_nan() {
        "—".to_owned()
    } else {
        format!("{ours:.digits$}")
    };
    match paper {
        Some(p) if !p.is_nan() => format!("{ours} ({p:.digits$})"),
        _ => ours,
    }
}

/// The table as Markdown.
pub fn table(sets: &[SetResult], step_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "H2Arm study (simulated) — the paper's numbers in parentheses"
    );
    let _ = writeln!(
        s,
        "time = steps × {step_s} s of simulated motion + the controller's measured decision time\n"
    );
    let _ = writeln!(
        s,
        "| controller | noise w | episodes | success % | avg steps | avg time [s] | avg time/step [s] | decision [ms/step] | success by corner |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---|");
    for set in sets.iter().filter(|s| !s.episodes.is_empty()) {
        let p = set.paper;
        let corners: Vec<String> = set
            .per_corner()
            .iter()
            .map(|(c, k, n)| format!("Ref{c} {k}/{n}"))
            .collect();
        let decision_ms = set.mean(|e| 1e3 * e.compute / (e.steps.max(1) as f64));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            set.label,
            if set.noise == 0.0 {
                "no".to_owned()
            } else {
                format!("{}", set.noise)
            },
            set.episodes.len(),
            cell(set.success_rate(), p.map(|p| p.0), 1),
            cell(set.mean_steps(), p.map(|p| p.1), 2),
            cell(set.mean(|e| e.time), p.map(|p| p.2), 2),
            cell(
                set.mean(|e| e.time / e.steps.max(1) as f64),
                p.map(|p| p.3),
                2
            ),
            if decision_ms.is_nan() {
                "—".to_owned()
            } else {
                format!("{decision_ms:.3}")
            },
            corners.join(", "),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_shows_ours_next_to_the_paper() {
        let e = |corner, success, steps| EpisodeResult {
            corner,
            success,
            steps,
            time: steps as f64 * 0.4,
            compute: 0.0,
        };
        let set = SetResult {
            label: "CDL".into(),
            noise: 0.0,
            paper: paper_row("CDL", 0.0),
            episodes: vec![e(1, true, 10), e(3, false, 100)],
        };
        assert_eq!(set.success_rate(), 50.0);
        assert_eq!(set.mean_steps(), 10.0);
        assert_eq!(set.per_corner(), vec![(1, 1, 1), (3, 0, 1)]);
        let t = table(&[set], 0.4);
        assert!(
            t.contains(
                "| CDL | no | 2 | 50.0 (100.0) | 10.00 (18.25) | 4.00 (6.98) | 0.40 (0.38) |"
            ),
            "{t}"
        );
        assert!(t.contains("Ref1 1/1, Ref3 0/1"), "{t}");
    }
}
