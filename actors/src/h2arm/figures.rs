//! The H₂Arm report of a recorded study: the paper's kinds of figures, from the recording alone.
//!
//! Episodes are cut from `study.setup` (who drives, which corner, which noise) and scored from
//! `study.episode` (the outcome); the error comes from `camera.observation` (the blob's position
//! in the camera frame, minus the target's, m). Figures:
//! - `error_norm_<set>`: ‖e‖ against the step for the episodes of each test set (the paper's
//!   error plots);
//! - `error_components`: the components of e in the first test episode;
//! - `steps_to_level`: mean steps to bring ‖e‖ below decreasing levels, per test set;
//! - `trajectory_xy`: e projected on the image plane, per test episode of the first set, towards
//!   the target at the origin.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use runtime_core::message::EpisodePhase;
use runtime_core::record::Recorded;
use runtime_core::report::{Figure, Report, Series, Style, Table};

use super::msgs::Phase;
use super::task::error_of;

/// Error levels for `steps_to_level`, m (0.18 m is the starting error, 0.03 m the goal).
pub const LEVELS: [f64; 6] = [0.15, 0.12, 0.09, 0.06, 0.045, 0.03];
/// Episodes drawn per error-norm figure.
pub const EPISODES_PER_FIGURE: usize = 10;

#[derive(Clone, Debug, Default)]
struct Episode {
    phase: u64,
    controller: u64,
    noise: f64,
    corner: u64,
    errors: Vec<Vector3<f64>>,
    outcome: Option<(u32, u64)>,
}

fn set_label(controller: u64, noise: f64) -> String {
    let who = if controller == 0 {
        "BSP".to_owned()
    } else {
        format!("model {controller}")
    };
    format!("{who}, w={noise}")
}

fn file_label(controller: u64, noise: f64) -> String {
    format!("c{controller}_w{}", (noise * 1000.0).round() as u64)
}

fn episodes(messages: &[Recorded]) -> Vec<Episode> {
    let mut list: Vec<Episode> = Vec::new();
    let mut index: BTreeMap<u64, usize> = BTreeMap::new();
    let mut current: Option<usize> = None;
    // Only this system's messages (another system's study has a `study.setup` too).
    for m in messages
        .iter()
        .filter(|m| m.type_name.starts_with("h2arm.") || m.type_name.starts_with("rt."))
    {
        let j = &m.json;
        match m.topic.as_str() {
            "/study/setup" => {
                let n = j["episode"].as_u64().unwrap_or(0);
                let phase = j["phase"].as_u64().unwrap_or(0);
                if phase != Phase::Collect as u64 && phase != Phase::Evaluate as u64 {
                    current = None;
                    continue;
                }
                let i = *index.entry(n).or_insert_with(|| {
                    list.push(Episode::default());
                    list.len() - 1
                });
                let e = &mut list[i];
                e.phase = phase;
                e.controller = j["controller"].as_u64().unwrap_or(0);
                e.noise = j["noise_scale"].as_f64().unwrap_or(0.0);
                e.corner = j["corner"].as_u64().unwrap_or(0);
                current = Some(i);
            }
            "/camera/observation" => {
                if let Some(i) = current
                    && j["visible"].as_u64().unwrap_or(0) == 1
                    && let Some(r) = j["r"].as_array()
                {
                    let r: Vec<f64> = r.iter().filter_map(|v| v.as_f64()).collect();
                    if r.len() == 3 {
                        list[i].errors.push(error_of(&[r[0], r[1], r[2]]).into());
                    }
                }
            }
            "/study/episode" => {
                let phase = j["phase"].as_u64().unwrap_or(0) as u32;
                if phase == EpisodePhase::Started as u32 {
                    continue;
                }
                if let Some(&i) = index.get(&j["episode"].as_u64().unwrap_or(u64::MAX)) {
                    list[i].outcome = Some((phase, j["steps"].as_u64().unwrap_or(0)));
                }
            }
            _ => {}
        }
    }
    list
}

/// The report, or `None` if the recording holds no H₂Arm study.
pub fn report(messages: &[Recorded]) -> Option<Report> {
    let eps = episodes(messages);
    if eps.is_empty() {
        return None;
    }
    let mut sets: BTreeMap<(u64, u64, u64), Vec<&Episode>> = BTreeMap::new();
    for e in &eps {
        let key = (e.phase, e.controller, (e.noise * 1e6).round() as u64);
        sets.entry(key).or_default().push(e);
    }
    let mut table = Table {
        header: [
            "phase",
            "controller",
            "noise w",
            "episodes",
            "succeeded",
            "success %",
            "mean steps (succeeded)",
            "success by corner",
        ]
        .map(str::to_owned)
        .to_vec(),
        rows: Vec::new(),
    };
    let mut figures = Vec::new();
    let mut levels = Vec::new();
    for (&(phase, controller, _), list) in &sets {
        let noise = list[0].noise;
        let ok: Vec<&&Episode> = list
            .iter()
            .filter(|e| {
                e.outcome
                    .is_some_and(|(p, _)| p == EpisodePhase::Succeeded as u32)
            })
            .collect();
        let mean_steps = if ok.is_empty() {
            "—".to_owned()
        } else {
            let s: u64 = ok.iter().map(|e| e.outcome.map_or(0, |o| o.1)).sum();
            format!("{:.2}", s as f64 / ok.len() as f64)
        };
        let corners: Vec<String> = (1..=4)
            .filter_map(|c| {
                let all = list.iter().filter(|e| e.corner == c).count();
                let good = ok.iter().filter(|e| e.corner == c).count();
                (all > 0).then(|| format!("Ref{c} {good}/{all}"))
            })
            .collect();
        table.rows.push(vec![
            if phase == Phase::Collect as u64 {
                "collect".into()
            } else {
                "evaluate".into()
            },
            if controller == 0 {
                "BSP".into()
            } else {
                format!("model {controller}")
            },
            format!("{noise}"),
            list.len().to_string(),
            ok.len().to_string(),
            format!("{:.1}", 100.0 * ok.len() as f64 / list.len() as f64),
            mean_steps,
            corners.join(", "),
        ]);
        if phase != Phase::Evaluate as u64 {
            continue;
        }
        let label = set_label(controller, noise);
        figures.push(Figure {
            name: format!("error_norm_{}", file_label(controller, noise)),
            title: format!("error norm, {label}"),
            x_label: "step".into(),
            y_label: "‖e‖ [m]".into(),
            series: list
                .iter()
                .take(EPISODES_PER_FIGURE)
                .enumerate()
                .map(|(k, e)| Series {
                    label: format!("episode {} (Ref{})", k + 1, e.corner),
                    points: e
                        .errors
                        .iter()
                        .enumerate()
                        .map(|(s, r)| (s as f64, r.norm()))
                        .collect(),
                })
                .collect(),
            style: Style::Lines,
            equal_axes: false,
        });
        levels.push(Series {
            label,
            points: LEVELS
                .iter()
                .filter_map(|&level| {
                    let steps: Vec<usize> = list
                        .iter()
                        .filter_map(|e| e.errors.iter().position(|r| r.norm() < level))
                        .collect();
                    (!steps.is_empty()).then(|| {
                        (
                            level,
                            steps.iter().sum::<usize>() as f64 / steps.len() as f64,
                        )
                    })
                })
                .collect(),
        });
    }
    let tests: Vec<&Episode> = eps
        .iter()
        .filter(|e| e.phase == Phase::Evaluate as u64)
        .collect();
    if let Some(first) = tests.first() {
        figures.push(Figure {
            name: "error_components".into(),
            title: format!(
                "error components, first test episode ({}, Ref{})",
                set_label(first.controller, first.noise),
                first.corner
            ),
            x_label: "step".into(),
            y_label: "e [m]".into(),
            series: ["x", "y", "z"]
                .iter()
                .enumerate()
                .map(|(i, axis)| Series {
                    label: format!("e{axis}"),
                    points: first
                        .errors
                        .iter()
                        .enumerate()
                        .map(|(s, r)| (s as f64, r[i]))
                        .collect(),
                })
                .collect(),
            style: Style::LinesAndPoints,
            equal_axes: false,
        });
        let same: Vec<&&Episode> = tests
            .iter()
            .filter(|e| e.controller == first.controller && e.noise == first.noise)
            .take(EPISODES_PER_FIGURE)
            .collect();
        figures.push(Figure {
            name: "trajectory_xy".into(),
            title: format!(
                "error in the image plane, {} (target at the origin)",
                set_label(first.controller, first.noise)
            ),
            x_label: "e_x [m]".into(),
            y_label: "e_y [m]".into(),
            series: same
                .iter()
                .enumerate()
                .map(|(k, e)| Series {
                    label: format!("episode {} (Ref{})", k + 1, e.corner),
                    points: e.errors.iter().map(|r| (r[0], r[1])).collect(),
                })
                .collect(),
            style: Style::LinesAndPoints,
            equal_axes: true,
        });
    }
    if !levels.is_empty() {
        figures.push(Figure {
            name: "steps_to_level".into(),
            title: "mean steps to bring the error below a level (test sets)".into(),
            x_label: "error level [m]".into(),
            y_label: "mean steps".into(),
            series: levels,
            style: Style::LinesAndPoints,
            equal_axes: false,
        });
    }
    Some(Report {
        title: "H2Arm study — from the recording".into(),
        figures,
        table,
        notes: vec![
            "controller 0 is the BSP teacher; model k is the k-th entry of the study's `models`."
                .into(),
            "steps count camera observations (0.4 s each) from the episode's start.".into(),
        ],
    })
}
