//! The ground robot's report (`runtime report` on a recording of a study): per track, the maze
//! with the paths driven (the driver's first drive and every lap test of the learned policy),
//! a LIDAR scan from the start (cast here from the track's walls, as the sensor casts it), and
//! a table of every method's scores next to the paper's.
//!
//! The paths come from `plant.state`, which the study topologies record; the scores from
//! `trainer.results`; the episodes from `study.setup`.

use runtime_core::record::Recorded;
use runtime_core::report::{Figure, Report, Series, Style, Table};
use serde::de::DeserializeOwned;

use super::msgs::{CarState, METHODS, Phase, RunSetup, TrainResult};
use super::study::tables::PAPER;
use super::world::car::{Car, CarParams};
use super::world::lidar::{self, LidarParams};
use super::world::track::{TRACKS, Track};
use super::world::{Segment, Vector2};

/// The topics the report reads (the study topologies record them).
pub const TOPICS: [&str; 3] = ["study.setup", "trainer.results", "plant.state"];

/// Every `decimate`-th car position of a path.
const DECIMATE: usize = 10;

fn decode<M: DeserializeOwned>(m: &Recorded, type_name: &str) -> Option<M> {
    (m.type_name == type_name)
        .then(|| serde_json::from_value(m.json.clone()).ok())
        .flatten()
}

/// The walls chained into polylines (consecutive segments that share an end).
fn wall_lines(walls: &[Segment]) -> Vec<Vec<(f64, f64)>> {
    let mut lines: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut last: Option<Vector2<f64>> = None;
    for w in walls {
        match (last, lines.last_mut()) {
            (Some(end), Some(line)) if (end - w.a).norm() < 1e-9 => line.push((w.b.x, w.b.y)),
            _ => lines.push(vec![(w.a.x, w.a.y), (w.b.x, w.b.y)]),
        }
        last = Some(w.b);
    }
    lines
}

/// One path: which episode, and the positions.
struct Path {
    label: String,
    track: usize,
    points: Vec<(f64, f64)>,
}

/// The report of a recorded ground-robot study, if the recording is one.
pub fn report(messages: &[Recorded]) -> Option<Report> {
    if !messages
        .iter()
        .any(|m| m.type_name == "ground_robot.RunSetup")
    {
        return None;
    }
    let mut ordered: Vec<&Recorded> = messages.iter().collect();
    ordered.sort_by_key(|m| (m.log_time, m.topic != "/study/setup"));
    let mut paths: Vec<Path> = Vec::new();
    let mut current: Option<usize> = None;
    let mut results: Vec<TrainResult> = Vec::new();
    let mut seen = 0usize;
    for m in ordered {
        match m.topic.as_str() {
            "/study/setup" => {
                let Some(s) = decode::<RunSetup>(m, "ground_robot.RunSetup") else {
                    continue;
                };
                current = None;
                let label = match Phase::from_u64(s.phase) {
                    Some(Phase::Drive) if s.run == 0 => "driver, drive 1".to_owned(),
                    Some(Phase::Laps) => format!("policy, lap test {}", s.run + 1),
                    _ => continue,
                };
                paths.push(Path {
                    label,
                    track: s.track as usize,
                    points: Vec::new(),
                });
                current = Some(paths.len() - 1);
                seen = 0;
            }
            "/plant/state" => {
                let (Some(k), Some(s)) = (current, decode::<CarState>(m, "ground_robot.CarState"))
                else {
                    continue;
                };
                if s.track as usize == paths[k].track && seen.is_multiple_of(DECIMATE) {
                    paths[k].points.push((s.pose[0], s.pose[1]));
                }
                seen += 1;
            }
            "/trainer/results" => {
                if let Some(r) = decode::<TrainResult>(m, "ground_robot.TrainResult") {
                    results.push(r);
                }
            }
            _ => {}
        }
    }
    let mut figures = Vec::new();
    for t in 0..TRACKS {
        let Ok(track) = Track::new(t) else { continue };
        let mut series: Vec<Series> = wall_lines(track.walls())
            .into_iter()
            .map(|points| Series {
                label: "walls".into(),
                points,
            })
            .collect();
        series.extend(
            paths
                .iter()
                .filter(|p| p.track == t && !p.points.is_empty())
                .map(|p| Series {
                    label: p.label.clone(),
                    points: p.points.clone(),
                }),
        );
        figures.push(Figure {
            name: format!("maze_track{}", t + 1),
            title: format!("Track {}: the walls and the paths driven", t + 1),
            x_label: "x [m]".into(),
            y_label: "y [m]".into(),
            series,
            style: Style::Lines,
            equal_axes: true,
        });
        figures.push(scan_figure(&track, t));
    }
    let mut table = Table {
        header: [
            "data set",
            "method",
            "train acc. %",
            "train RMSE",
            "test acc. %",
            "test RMSE",
            "paper train acc. %",
            "paper train RMSE",
            "paper test acc. %",
            "paper test RMSE",
        ]
        .map(String::from)
        .to_vec(),
        rows: Vec::new(),
    };
    for r in &results {
        let (t, k) = (r.track as usize, r.method as usize);
        let (Some(name), Some(paper)) = (METHODS.get(k), PAPER.get(t).and_then(|p| p.get(k)))
        else {
            continue;
        };
        let cell = |ok: bool, v: f64, pct: bool| match (ok, pct) {
            (false, _) => "failed".to_owned(),
            (true, true) => format!("{:.2}", 100.0 * v),
            (true, false) => format!("{v:.4}"),
        };
        let ok = r.ok == 1;
        table.rows.push(vec![
            (t + 1).to_string(),
            (*name).to_owned(),
            cell(ok, r.train[0], true),
            cell(ok, r.train[1], false),
            cell(ok, r.test[0], true),
            cell(ok, r.test[1], false),
            format!("{:.2}", paper[0]),
            format!("{:.4}", paper[1]),
            format!("{:.2}", paper[2]),
            format!("{:.4}", paper[3]),
        ]);
    }
    Some(Report {
        title: "Ground robot: learning from demonstration (Fu et al. 2019)".into(),
        figures,
        table,
        notes: vec![
            "Paths: every tenth car position at 100 Hz; the driver's first drive and each lap test of the learned policy.".into(),
            "Scans: cast from the track's start pose with the default LIDAR (seeded noise and dropouts).".into(),
        ],
    })
}

/// A LIDAR scan from the track's start, in the car's frame (x ahead, y left); dropouts left out.
fn scan_figure(track: &Track, t: usize) -> Figure {
    let p = LidarParams::default();
    let pose = Car::new(track.start()).lidar_pose(&CarParams::default());
    let mut ranges = vec![0.0f32; p.beams];
    let mut rng = super::seeded(t as u64);
    let points = match lidar::scan(&p, track.walls(), pose, &mut rng, &mut ranges) {
        Ok(()) => ranges
            .iter()
            .enumerate()
            .filter(|(_, r)| **r > 0.0)
            .map(|(i, r)| {
                let a = p.angle(i);
                (f64::from(*r) * a.cos(), f64::from(*r) * a.sin())
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    Figure {
        name: format!("scan_track{}", t + 1),
        title: format!("Track {}: a LIDAR scan from the start (car frame)", t + 1),
        x_label: "ahead [m]".into(),
        y_label: "left [m]".into(),
        series: vec![Series {
            label: format!("{} beams, 270°", p.beams),
            points,
        }],
        style: Style::LinesAndPoints,
        equal_axes: true,
    }
}
