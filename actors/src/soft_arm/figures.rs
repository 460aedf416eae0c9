//! The soft-arm report of a recorded study (`runtime report`, or `up` with `record:`): the
//! paper's kinds of figures and Tables IV–VII, from the recording alone.
//!
//! The episodes are scored again from what was recorded, the way [`super::study`] scores them
//! live, so the table repeats the printed one: the study ticks on each `mocap.observation`;
//! at each tick it takes the newest end-effector of the episode's arm (`plant.truth` or
//! `learned.points`) stamped after the episode began, the first of them being the rest the
//! lead-in starts from, and scores it against [`Shape::reference`] while [`Shape::scored`].
//! Figures:
//! - `training_curve`: the rolling tracking error of the training episodes against the
//!   environment steps (`trainer.status`; the paper's Fig. 5, which plateaus near 8.5 mm);
//! - `path_<shape>_<arm>[_<g>g]`: the first trial's end-effector in the x–y plane against its
//!   reference (the paper's Figs. 7 and 8);
//! - `errors_<table>`: the distribution of the Cartesian error per set of a table (sorted
//!   errors against their fraction, so the IQR can be read off at 0.25 and 0.75).
//!
//! Table I's fits (`trainer.table`) go into the notes as the study prints them.

use std::collections::BTreeMap;

use runtime_core::record::Recorded;
use runtime_core::report::{Figure, Report, Series, Style, Table};
use serde::de::DeserializeOwned;

use super::msgs::{Environment, EpisodeSetup, FitResult, Phase, Points, TrainingStatus};
use super::paths::{Shape, TaskSpace};
use super::report::{EpisodeRecord, PaperTable, SetResult, table_one};

/// The paper's training-curve plateau (Fig. 5), mm.
pub const PAPER_PLATEAU_MM: f64 = 8.5;

/// Voxel side for the reachability column, m: finer than the training paths' 2 cm, so that
/// "inside" means within about 1–2 cm of a babbled position; 5 mm leaves gaps that 30 000
/// babbling samples do not fill.
pub const REACH_VOXEL_M: f64 = 0.01;

/// The topics the report reads; a topology's `record.topics` should hold them.
pub const TOPICS: [&str; 6] = [
    "study.setup",
    "mocap.observation",
    "plant.truth",
    "learned.points",
    "trainer.status",
    "trainer.table",
];

fn decode<M: DeserializeOwned>(m: &Recorded, type_name: &str) -> Option<M> {
    (m.type_name == type_name)
        .then(|| serde_json::from_value(m.json.clone()).ok())
        .flatten()
}

struct Running {
    setup: EpisodeSetup,
    shape: Shape,
    start: u64,
    rest: Option<[f64; 3]>,
    record: EpisodeRecord,
}

/// What a recording holds of a study.
#[derive(Default)]
struct Study {
    sets: Vec<SetResult>,
    /// The setups of `sets`, by set.
    setups: Vec<EpisodeSetup>,
    babbled_g: Vec<f64>,
    /// Where the plant's end-effector went while babbling, per data set (as `babbled_g`;
    /// `None` where none of it was recorded), in [`REACH_VOXEL_M`] voxels.
    babbled_spaces: Vec<Option<TaskSpace>>,
    fits: Vec<FitResult>,
    curve: Vec<(f64, f64)>,
}

impl Study {
    fn read(messages: &[Recorded]) -> Self {
        let mut study = Study::default();
        let (mut truth, mut learned): (Option<Points>, Option<Points>) = (None, None);
        let mut running: Option<Running> = None;
        let mut babbling = false;
        let mut babbled_ee: Vec<Vec<[f64; 3]>> = Vec::new();
        // The study publishes an episode's setup at the tick of the observation it acts on:
        // that observation ends the episode before (its last scored sample) and is not part
        // of the next one, so it comes first.
        let mut ordered: Vec<&Recorded> = messages.iter().collect();
        ordered.sort_by_key(|m| (m.log_time, m.topic == "/study/setup"));
        for m in ordered {
            match m.topic.as_str() {
                "/study/setup" => {
                    let Some(s) = decode::<EpisodeSetup>(m, "soft_arm.EpisodeSetup") else {
                        continue;
                    };
                    study.close(running.take());
                    babbling = Phase::from_u64(s.phase) == Some(Phase::Babble);
                    match Phase::from_u64(s.phase) {
                        Some(Phase::Babble) => {
                            study.babbled_g.push(s.payload_g);
                            babbled_ee.push(Vec::new());
                        }
                        Some(Phase::Run) => {
                            running = Shape::from_u32(s.shape).map(|shape| Running {
                                setup: s,
                                shape,
                                start: s.header.stamp_ns,
                                rest: None,
                                record: EpisodeRecord::default(),
                            });
                        }
                        _ => {}
                    }
                }
                "/plant/truth" => {
                    truth = decode(m, "soft_arm.Points").or(truth);
                    if babbling && let (Some(p), Some(set)) = (truth, babbled_ee.last_mut()) {
                        set.push(p.ee);
                    }
                }
                "/learned/points" => learned = decode(m, "soft_arm.Points").or(learned),
                "/mocap/observation" => {
                    let Some(run) = running.as_mut() else {
                        continue;
                    };
                    let source = match Environment::from_u32(run.setup.environment) {
                        Some(Environment::Plant) => truth,
                        _ => learned,
                    };
                    // As the study computes it (`Time::since`, a `Duration`), to the bit.
                    let t = std::time::Duration::from_nanos(m.log_time.saturating_sub(run.start))
                        .as_secs_f64();
                    if let Some(p) = source.filter(|p| p.header.stamp_ns > run.start) {
                        let rest = *run.rest.get_or_insert(p.ee);
                        if run.shape.scored(t) {
                            let r = run.shape.reference(&rest, t);
                            run.record
                                .errors
                                .push(std::array::from_fn(|i| p.ee[i] - r[i]));
                            run.record.path.push(p.ee);
                        }
                    }
                    if t >= run.shape.episode_s() {
                        study.close(running.take());
                    }
                }
                "/trainer/status" => {
                    if let Some(s) = decode::<TrainingStatus>(m, "soft_arm.TrainingStatus")
                        && s.rolling_error_m.is_finite()
                    {
                        study.curve.push((s.steps as f64, 1e3 * s.rolling_error_m));
                    }
                }
                "/trainer/table" => study
                    .fits
                    .extend(decode::<FitResult>(m, "soft_arm.FitResult")),
                _ => {}
            }
        }
        study.close(running.take());
        study.babbled_spaces = babbled_ee
            .iter()
            .map(|ee| (!ee.is_empty()).then(|| TaskSpace::from_points(ee, REACH_VOXEL_M)))
            .collect();
        study
    }

    /// Files a finished (or cut-short) episode under its set: a first trial opens a set, as
    /// the study's does.
    fn close(&mut self, run: Option<Running>) {
        let Some(run) = run else { return };
        let s = run.setup;
        if s.trial == 0 || self.sets.is_empty() {
            let environment = Environment::from_u32(s.environment).unwrap_or(Environment::Plant);
            self.sets.push(SetResult {
                label: run.shape.label().to_owned(),
                table: PaperTable::of(run.shape == Shape::PayloadCircle, environment),
                payload_g: s.payload_g,
                seen: self.babbled_g.iter().any(|g| (g - s.payload_g).abs() < 0.5),
                episodes: Vec::new(),
            });
            self.setups.push(s);
        }
        if let Some(set) = self.sets.last_mut() {
            set.episodes.push(run.record);
        }
    }
}

fn environment_name(s: &EpisodeSetup) -> &'static str {
    match Environment::from_u32(s.environment) {
        Some(Environment::Learned) => "learned",
        _ => "plant",
    }
}

fn set_name(set: &SetResult, setup: &EpisodeSetup) -> String {
    let shape = Shape::from_u32(setup.shape).map_or("shape", |s| match s {
        Shape::Circle => "circle",
        Shape::Lemniscate => "lemniscate",
        Shape::WavyCircle => "wavy_circle",
        Shape::PayloadCircle => "payload_circle",
    });
    let mut name = format!("{shape}_{}", environment_name(setup));
    if set.table.with_payloads() {
        name += &format!("_{:.0}g", set.payload_g);
    }
    name
}

fn row_label(set: &SetResult) -> String {
    if set.table.with_payloads() {
        format!("{:.0} g{}", set.payload_g, if set.seen { "" } else { "*" })
    } else {
        set.label.clone()
    }
}

fn path_figure(set: &SetResult, setup: &EpisodeSetup, name: &str) -> Option<Figure> {
    let first = set.episodes.first()?;
    let shape = Shape::from_u32(setup.shape)?;
    let lap = shape.duration_s();
    let reference = (0..=400)
        .map(|k| {
            let p = shape.point(lap * f64::from(k) / 400.0);
            (1e3 * p[0], 1e3 * p[1])
        })
        .collect();
    let path = first
        .path
        .iter()
        .map(|p| (1e3 * p[0], 1e3 * p[1]))
        .collect();
    Some(Figure {
        name: format!("path_{name}"),
        title: format!(
            "{} on the {} arm{}, first trial",
            set.label,
            environment_name(setup),
            if set.table.with_payloads() {
                format!(", {:.0} g", set.payload_g)
            } else {
                String::new()
            }
        ),
        x_label: "x [mm]".into(),
        y_label: "y [mm]".into(),
        series: vec![
            Series {
                label: "reference".into(),
                points: reference,
            },
            Series {
                label: "end-effector".into(),
                points: path,
            },
        ],
        style: Style::Lines,
        equal_axes: true,
    })
}

fn error_figure(table: PaperTable, sets: &[&SetResult]) -> Figure {
    let series = sets
        .iter()
        .map(|set| {
            let mut e: Vec<f64> = set
                .episodes
                .iter()
                .flat_map(|ep| ep.errors.iter())
                .map(|v| 1e3 * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
                .collect();
            e.sort_by(f64::total_cmp);
            let n = e.len().max(1) as f64;
            Series {
                label: row_label(set),
                points: e
                    .into_iter()
                    .enumerate()
                    .map(|(k, x)| (x, (k as f64 + 0.5) / n))
                    .collect(),
            }
        })
        .collect();
    Figure {
        name: format!("errors_{}", table.numeral().to_lowercase()),
        title: format!("{}: Cartesian error distribution", table.title()),
        x_label: "error [mm]".into(),
        y_label: "fraction of samples".into(),
        series,
        style: Style::Lines,
        equal_axes: false,
    }
}

impl Study {
    /// The share of a set's reference points inside the task space babbling reached with the
    /// babbled payload nearest the set's (the plant's end-effector while babbling, in
    /// [`REACH_VOXEL_M`] voxels and their neighbours: within about 1–2 cm of where it went),
    /// %; `None` without babbling recorded.
    fn reachable_percent(&self, set: &SetResult) -> Option<f64> {
        let (_, space) = self
            .babbled_g
            .iter()
            .zip(&self.babbled_spaces)
            .filter_map(|(g, space)| Some(((g - set.payload_g).abs(), space.as_ref()?)))
            .min_by(|a, b| a.0.total_cmp(&b.0))?;
        let (mut inside, mut n) = (0usize, 0usize);
        for e in &set.episodes {
            for (p, d) in e.path.iter().zip(&e.errors) {
                let r: [f64; 3] = std::array::from_fn(|i| p[i] - d[i]);
                inside += usize::from(space.contains(&r));
                n += 1;
            }
        }
        (n > 0).then(|| 100.0 * inside as f64 / n as f64)
    }
}

/// How far the end-effector moved between consecutive scored samples of a set's trials, mm
/// (mean, max), and how far its reference did (mean): a smooth tracker moves about as far as
/// its reference, a bang-bang one much farther.
fn steps_mm(set: &SetResult) -> ((f64, f64), f64) {
    let dist =
        |a: [f64; 3], b: [f64; 3]| 1e3 * (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
    let (mut ee, mut reference, mut max, mut n) = (0.0, 0.0, 0.0f64, 0usize);
    for e in &set.episodes {
        let refs: Vec<[f64; 3]> = e
            .path
            .iter()
            .zip(&e.errors)
            .map(|(p, d)| std::array::from_fn(|i| p[i] - d[i]))
            .collect();
        for k in 1..e.path.len() {
            let step = dist(e.path[k], e.path[k - 1]);
            ee += step;
            max = max.max(step);
            reference += dist(refs[k], refs[k - 1]);
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    ((ee / n, max), reference / n)
}

/// The test sets of a recorded study, scored as the study scored them live (see the module
/// docs), in the order they ran.
pub fn scored_sets(messages: &[Recorded]) -> Vec<SetResult> {
    Study::read(messages).sets
}

/// The report, or `None` if the recording holds no soft-arm study.
pub fn report(messages: &[Recorded]) -> Option<Report> {
    if !messages
        .iter()
        .any(|m| m.type_name == "soft_arm.EpisodeSetup")
    {
        return None;
    }
    let study = Study::read(messages);
    let mut figures = Vec::new();
    if !study.curve.is_empty() {
        let (first, last) = (study.curve[0].0, study.curve[study.curve.len() - 1].0);
        figures.push(Figure {
            name: "training_curve".into(),
            title: "Rolling tracking error of the training episodes (the paper's Fig. 5)".into(),
            x_label: "environment steps".into(),
            y_label: "rolling error [mm]".into(),
            series: vec![
                Series {
                    label: "ours".into(),
                    points: study.curve.clone(),
                },
                Series {
                    label: "paper's plateau".into(),
                    points: vec![(first, PAPER_PLATEAU_MM), (last, PAPER_PLATEAU_MM)],
                },
            ],
            style: Style::Lines,
            equal_axes: false,
        });
    }
    let mut table = Table {
        header: [
            "table",
            "set",
            "arm",
            "payload g",
            "trials",
            "|Δx| ours",
            "|Δx| paper",
            "|Δy| ours",
            "|Δy| paper",
            "|Δz| ours",
            "|Δz| paper",
            "mean mm",
            "step mm (mean / max)",
            "reference step mm",
            "reference in babbled space %",
        ]
        .map(str::to_owned)
        .to_vec(),
        rows: Vec::new(),
    };
    let mut by_table: BTreeMap<&str, (PaperTable, Vec<&SetResult>)> = BTreeMap::new();
    for (set, setup) in study.sets.iter().zip(&study.setups) {
        let name = set_name(set, setup);
        figures.extend(path_figure(set, setup, &name));
        by_table
            .entry(set.table.numeral())
            .or_insert((set.table, Vec::new()))
            .1
            .push(set);
        let spreads = set.spreads();
        let paper = set.table.paper(&set.label, set.payload_g);
        let mut row = vec![
            set.table.numeral().to_owned(),
            row_label(set),
            environment_name(setup).to_owned(),
            format!("{:.0}", set.payload_g),
            set.episodes.len().to_string(),
        ];
        for (a, spread) in spreads.iter().enumerate() {
            row.push(spread.iqr());
            row.push(paper.map_or_else(
                || "–".into(),
                |p| format!("[{:.1} {:.1}]", p[a][0], p[a][1]),
            ));
        }
        row.push(format!("{:.1}", set.mean_error_mm()));
        let (ee, reference) = steps_mm(set);
        row.push(format!("{:.1} / {:.1}", ee.0, ee.1));
        row.push(format!("{:.1}", reference));
        row.push(
            study
                .reachable_percent(set)
                .map_or_else(|| "–".into(), |r| format!("{r:.0}")),
        );
        table.rows.push(row);
    }
    figures.extend(by_table.values().map(|(t, sets)| error_figure(*t, sets)));
    let mut notes = vec![
        "IQRs are [25th 75th] percentiles of |Δ| per axis over every scored sample of a set's trials, ours then the paper's; * = a payload not seen in babbling; steps are the end-effector's and the reference's moves between consecutive 0.1 s samples; the last column is the share of the reference within about 1–2 cm of where the plant's end-effector went while babbling with the nearest babbled payload (1 cm voxels and their neighbours).".to_owned(),
    ];
    if !study.fits.is_empty() {
        notes.extend(table_one(&study.fits).lines().map(str::to_owned));
    }
    Some(Report {
        title: "Soft arm (AM-I-Support): Tables IV–VII, ours beside the paper's".into(),
        figures,
        table,
        notes,
    })
}
