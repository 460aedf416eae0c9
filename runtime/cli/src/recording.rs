//! Recording a run to MCAP and writing its report (`up --record`, `runtime report`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use runtime_core::topology::Topology;

use crate::plot;

/// Writes the report of the recorded run `files` next to them (in `report/`), if this build
/// knows the system.
pub fn report_after_run(files: &[PathBuf]) {
    let Some(dir) = files.first().and_then(|f| f.parent()) else {
        return;
    };
    let out = dir.join("report");
    let recognised = files
        .iter()
        .filter_map(|f| runtime_core::record::read(f).ok())
        .flat_map(|(m, _)| m)
        .collect::<Vec<_>>();
    let mut messages = recognised;
    messages.sort_by_key(|m| m.log_time);
    let Some(report) = actors::report(&messages) else {
        return;
    };
    match plot::write(&report, &out) {
        Ok(files) => eprintln!(
            "report of the run: {} ({} files)",
            out.join("summary.md").display(),
            files.len()
        ),
        Err(e) => tracing::warn!("writing the report failed: {e:#}"),
    }
}

/// `runtime report`: the figures and table of recorded runs, into `out`.
pub fn report(files: &[PathBuf], out: &Path) -> anyhow::Result<ExitCode> {
    let mut messages = Vec::new();
    for f in files {
        let (mut m, complete) = runtime_core::record::read(f)?;
        if !complete {
            tracing::warn!(
                "{} ends early (a killed run?): reporting its {} complete messages",
                f.display(),
                m.len()
            );
        }
        messages.append(&mut m);
    }
    messages.sort_by_key(|m| m.log_time);
    let Some(report) = actors::report(&messages) else {
        anyhow::bail!(
            "no system this build knows how to report on is in {} ({} messages)",
            files
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            messages.len()
        );
    };
    let written = plot::write(&report, out)?;
    println!("{}", report.table.markdown());
    println!(
        "report: {} files in {} (summary: {})",
        written.len(),
        out.display(),
        out.join("summary.md").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Starts recording `t`'s topics to `path`, if given; a deterministic run (`sim`) never drops.
pub fn start_recording(
    t: &Topology,
    path: Option<&Path>,
    sim: bool,
) -> anyhow::Result<Option<Arc<runtime_core::record::Recorder>>> {
    let Some(path) = path else { return Ok(None) };
    let topics = t
        .record
        .as_ref()
        .and_then(|r| r.topics.clone())
        .map(|t| t.into_iter().collect());
    let codecs = runtime_core::record::codecs(&actors::registry());
    let recorder = runtime_core::record::Recorder::create(path, codecs, topics)?;
    if sim {
        recorder.wait_when_full();
    }
    tracing::info!("recording to {}", path.display());
    Ok(Some(recorder))
}

/// Closes the recording and says how many messages it holds.
pub fn finish_recording(
    recorder: Option<Arc<runtime_core::record::Recorder>>,
    path: Option<&Path>,
) -> anyhow::Result<()> {
    if let (Some(r), Some(path)) = (recorder, path) {
        let n = r.finish()?;
        eprintln!("recorded {n} messages to {}", path.display());
    }
    Ok(())
}

/// `RUN.mcap` → `RUN.NODE.mcap`: one recording per node process.
pub fn node_recording(path: &Path, node: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}.{node}.mcap"))
}
