//! The study's tables, shaped like the paper's (Tables I, IV–VII), with the paper's numbers
//! beside ours.
//!
//! Table I: the interquartile range of the end-effector's one-step prediction error over the
//! test windows, per model and history T, with the persistence baseline (`x̂_{t+1} = x_t`).
//! Tables IV–VII: the interquartile range of `|Δx|`, `|Δy|`, `|Δz|` (the end-effector against
//! the reference) over every scored sample of a set's trials, and the mean Cartesian error
//! (the paper quotes it for some rows of Tables V and VII).

use std::fmt::Write;

use super::model::ModelKind;
use super::msgs::{Environment, FitResult};
use super::stats::Spread;

/// Table I of the paper: `[p25, p75]` mm per T = 1..4, for ANN (eq. 2), LSTM, ANN (eq. 3).
pub const PAPER_TABLE_I: [[[f64; 2]; 3]; 4] = [
    [[10.2, 26.1], [10.5, 26.1], [10.6, 26.4]],
    [[4.2, 9.6], [3.7, 7.3], [3.6, 8.4]],
    [[1.2, 3.1], [0.8, 2.1], [1.0, 2.4]],
    [[1.2, 3.0], [0.7, 1.8], [1.0, 2.3]],
];

/// A paper row: label and `[p25, p75]` per axis, mm.
type PaperRow = (&'static str, [[f64; 2]; 3]);

/// Table IV (in simulation).
pub const PAPER_TABLE_IV: [PaperRow; 3] = [
    ("Lemniscate", [[1.1, 3.0], [1.2, 3.8], [1.6, 5.8]]),
    ("Circumference", [[1.3, 3.2], [1.1, 3.4], [2.3, 6.3]]),
    ("Wavy Circle", [[1.2, 3.8], [0.8, 3.1], [2.7, 7.9]]),
];

/// Table V (on the robot).
pub const PAPER_TABLE_V: [PaperRow; 3] = [
    ("Lemniscate", [[3.9, 8.9], [6.2, 13.0], [1.5, 6.0]]),
    ("Circumference", [[2.4, 9.0], [3.8, 8.8], [1.9, 12.6]]),
    ("Wavy Circle", [[3.5, 11.9], [4.2, 17.3], [2.4, 8.6]]),
];

/// Table VI (in simulation, with weights), by payload (g).
pub const PAPER_TABLE_VI: [(f64, [[f64; 2]; 3]); 4] = [
    (50.0, [[2.0, 7.4], [1.1, 7.4], [1.3, 4.3]]),
    (115.0, [[1.5, 7.6], [2.0, 7.8], [1.4, 3.7]]),
    (130.0, [[1.3, 7.3], [2.2, 7.8], [1.9, 4.8]]),
    (165.0, [[2.4, 9.6], [3.4, 11.6], [2.3, 6.9]]),
];

/// Table VII (on the robot, with weights), by payload (g).
pub const PAPER_TABLE_VII: [(f64, [[f64; 2]; 3]); 4] = [
    (50.0, [[2.7, 9.4], [3.5, 9.9], [6.4, 15.0]]),
    (115.0, [[1.4, 8.7], [2.4, 10.1], [9.4, 13.7]]),
    (130.0, [[2.4, 12.3], [4.4, 12.6], [11.1, 13.7]]),
    (165.0, [[3.5, 10.2], [2.6, 10.8], [8.1, 11.3]]),
];

/// The paper's policy size (§IV-D: "4995 parameters"), which 13-64-64-6 does not give.
pub const PAPER_POLICY_PARAMETERS: usize = 4995;

/// Which of the paper's tables a set belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PaperTable {
    /// Table IV: shapes on the learned arm.
    IV,
    /// Table V: shapes on the plant.
    V,
    /// Table VI: payloads on the learned arm.
    VI,
    /// Table VII: payloads on the plant.
    VII,
}

impl PaperTable {
    /// The table of a set on `environment`, with payloads (the 100 mm circle) or not.
    pub fn of(payloads: bool, environment: Environment) -> Self {
        match (payloads, environment) {
            (false, Environment::Learned) => PaperTable::IV,
            (false, Environment::Plant) => PaperTable::V,
            (true, Environment::Learned) => PaperTable::VI,
            (true, Environment::Plant) => PaperTable::VII,
        }
    }

    /// Its numeral (`"IV"`).
    pub fn numeral(self) -> &'static str {
        match self {
            PaperTable::IV => "IV",
            PaperTable::V => "V",
            PaperTable::VI => "VI",
            PaperTable::VII => "VII",
        }
    }

    /// Whether its rows are payloads (Tables VI and VII) rather than shapes.
    pub fn with_payloads(self) -> bool {
        matches!(self, PaperTable::VI | PaperTable::VII)
    }

    /// Its title as printed.
    pub fn title(self) -> &'static str {
        match self {
            PaperTable::IV => "Table IV: errors [mm] in simulation (the learned LSTM)",
            PaperTable::V => "Table V: errors [mm] on the robot (the physics plant)",
            PaperTable::VI => "Table VI: errors [mm] in simulation, with weights",
            PaperTable::VII => "Table VII: errors [mm] on the robot, with weights",
        }
    }

    /// The paper's `[p25, p75]` per axis for a row.
    pub fn paper(self, label: &str, payload_g: f64) -> Option<[[f64; 2]; 3]> {
        let by_payload = |rows: &[(f64, [[f64; 2]; 3])]| {
            rows.iter()
                .find(|(g, _)| (g - payload_g).abs() < 0.5)
                .map(|r| r.1)
        };
        let by_label = |rows: &[PaperRow]| rows.iter().find(|(l, _)| *l == label).map(|r| r.1);
        match self {
            PaperTable::IV => by_label(&PAPER_TABLE_IV),
            PaperTable::V => by_label(&PAPER_TABLE_V),
            PaperTable::VI => by_payload(&PAPER_TABLE_VI),
            PaperTable::VII => by_payload(&PAPER_TABLE_VII),
        }
    }
}

/// One scored episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeRecord {
    /// End-effector − reference, m, per scored sample.
    pub errors: Vec<[f64; 3]>,
    /// The end-effector, m, per scored sample.
    pub path: Vec<[f64; 3]>,
}

impl EpisodeRecord {
    /// Mean Cartesian error, m.
    pub fn mean_error_m(&self) -> f64 {
        let n = self.errors.len().max(1) as f64;
        self.errors
            .iter()
            .map(|e| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt())
            .sum::<f64>()
            / n
    }
}

/// One experiment set's trials.
#[derive(Clone, Debug, PartialEq)]
pub struct SetResult {
    /// Row label.
    pub label: String,
    /// Its table.
    pub table: PaperTable,
    /// The payload, g.
    pub payload_g: f64,
    /// Whether the forward model saw this payload in babbling.
    pub seen: bool,
    /// Its episodes.
    pub episodes: Vec<EpisodeRecord>,
}

impl SetResult {
    /// The spread of `|Δ|` per axis over every sample of every trial, mm.
    pub fn spreads(&self) -> [Spread; 3] {
        std::array::from_fn(|a| {
            Spread::of(
                self.episodes
                    .iter()
                    .flat_map(|e| e.errors.iter().map(move |v| 1e3 * v[a].abs())),
            )
        })
    }

    /// Mean Cartesian error over the trials, mm.
    pub fn mean_error_mm(&self) -> f64 {
        let n = self.episodes.len().max(1) as f64;
        1e3 * self
            .episodes
            .iter()
            .map(EpisodeRecord::mean_error_m)
            .sum::<f64>()
            / n
    }
}

fn pair(v: [f64; 2]) -> String {
    format!("[{:.1} {:.1}]", v[0], v[1])
}

/// Table I from the fitted models.
pub fn table_one(fits: &[FitResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Table I: prediction error IQR [mm] of the end-effector (test windows), ours | paper"
    );
    let _ = writeln!(
        s,
        "{:<3} {:>27} {:>27} {:>27} {:>14}",
        "T", "ANN, eq. 2", "LSTM, eq. 3", "ANN, eq. 3", "persistence"
    );
    let mut histories: Vec<u32> = fits.iter().map(|f| f.history).collect();
    histories.sort_unstable();
    histories.dedup();
    for t in histories {
        let mut line = format!("{t:<3}");
        let mut persistence = None;
        for (k, kind) in ModelKind::ALL.iter().enumerate() {
            let fit = fits.iter().find(|f| f.history == t && f.kind as usize == k);
            let ours = fit.map_or_else(|| "–".into(), |f| pair([f.ee_mm[0], f.ee_mm[2]]));
            let paper = PAPER_TABLE_I
                .get(t as usize - 1)
                .map_or_else(|| "–".into(), |row| pair(row[k]));
            let _ = write!(line, " {:>13} | {:<11}", ours, paper);
            if let Some(f) = fit {
                persistence = Some([f.persistence_mm[0], f.persistence_mm[2]]);
            }
            let _ = kind;
        }
        let _ = write!(
            line,
            " {:>14}",
            persistence.map_or_else(|| "–".into(), pair)
        );
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(s, "Models (parameters, epochs run / kept, test windows):");
    for f in fits {
        let kind = ModelKind::ALL
            .get(f.kind as usize)
            .map_or("?", |k| k.name());
        let _ = writeln!(
            s,
            "  {kind} T{}: {} parameters, {}/{} epochs, {} windows; mid-section mean error {:.2} ± {:.2} mm (99 % CI; paper 0.79–0.84)",
            f.history,
            f.parameters,
            f.epochs[0],
            f.epochs[1],
            f.windows[2],
            f.mid_mean_mm[0],
            f.mid_mean_mm[1]
        );
    }
    s
}

/// Tables IV–VII from the experiment sets (each table printed if any set belongs to it).
pub fn tracking_tables(sets: &[SetResult]) -> String {
    let mut s = String::new();
    for table in [
        PaperTable::IV,
        PaperTable::V,
        PaperTable::VI,
        PaperTable::VII,
    ] {
        let rows: Vec<&SetResult> = sets.iter().filter(|r| r.table == table).collect();
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(s, "{}, ours | paper", table.title());
        let _ = writeln!(
            s,
            "{:<16} {:>25} {:>25} {:>25} {:>10}",
            "", "|Δx|", "|Δy|", "|Δz|", "mean [mm]"
        );
        for r in rows {
            let sp = r.spreads();
            let paper = table.paper(&r.label, r.payload_g);
            let label = if table.with_payloads() {
                format!("{:.0} g{}", r.payload_g, if r.seen { "" } else { "*" })
            } else {
                r.label.clone()
            };
            let mut line = format!("{label:<16}");
            for a in 0..3 {
                let p = paper.map_or_else(|| "–".into(), |p| pair(p[a]));
                let _ = write!(line, " {:>11} | {:<11}", sp[a].iqr(), p);
            }
            let _ = write!(
                line,
                " {:>10.1}  ({} trial{})",
                r.mean_error_mm(),
                r.episodes.len(),
                if r.episodes.len() == 1 { "" } else { "s" }
            );
            let _ = writeln!(s, "{line}");
        }
        if sets.iter().any(|r| r.table == table && !r.seen) {
            let _ = writeln!(s, "(*) weight not seen during the forward model's training");
        }
        let _ = writeln!(s);
    }
    s
}
