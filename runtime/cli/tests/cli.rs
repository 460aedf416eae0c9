//! The `runtime` command as a user runs it.

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn runtime(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_runtime"))
        .args(args)
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .output()
        .expect("run the runtime binary")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn digest(out: &Output) -> String {
    let stdout = text(&out.stdout);
    let lines: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("trace digest: "))
        .collect();
    assert_eq!(
        lines.len(),
        1,
        "exactly one digest line expected in:\n{stdout}"
    );
    lines[0].trim_start_matches("trace digest: ").to_owned()
}

#[test]
fn check_succeeds_on_every_topology_file() {
    let mut files: Vec<_> = std::fs::read_dir(root().join("topology"))
        .expect("topology/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    files.sort();
    assert!(!files.is_empty());
    for f in files {
        let out = runtime(&["check", f.to_str().expect("utf-8 path")]);
        assert!(
            out.status.success(),
            "{}:\n{}",
            f.display(),
            text(&out.stderr)
        );
        let stdout = text(&out.stdout);
        assert!(
            stdout.contains("actors:") && stdout.contains("links:") && stdout.contains("is valid"),
            "{stdout}"
        );
    }
}

#[test]
fn check_shows_classes_rates_and_transports() {
    let out = runtime(&["check", "tests/fixtures/valid-placement.yaml"]);
    assert!(out.status.success());
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("realtime")
            && stdout.contains("500 Hz")
            && stdout.contains("on measurement, setpoint"),
        "{stdout}"
    );
    assert!(
        stdout.contains("via iceoryx2")
            && stdout.contains("via zenoh")
            && stdout.contains("via in-process"),
        "{stdout}"
    );
}

#[test]
fn check_fails_with_file_line_and_column() {
    let out = runtime(&["check", "tests/fixtures/invalid-unknown-kind.yaml"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("tests/fixtures/invalid-unknown-kind.yaml:15:11: unknown actor kind `demo.pdi`; did you mean `demo.pid`?"),
        "{stderr}"
    );
    assert!(stderr.contains("nothing was started"), "{stderr}");
}

#[test]
fn up_sim_repeats_its_digest_and_another_seed_changes_it() {
    let args = [
        "up",
        "topology/mass_spring.yaml",
        "--sim",
        "--duration",
        "2",
    ];
    let a = runtime(&args);
    let b = runtime(&args);
    assert!(a.status.success(), "{}", text(&a.stderr));
    assert_eq!(digest(&a), digest(&b));
    let c = runtime(&[
        "up",
        "topology/mass_spring.yaml",
        "--sim",
        "--duration",
        "2",
        "--seed",
        "8",
    ]);
    assert_ne!(digest(&a), digest(&c));
    assert_eq!(digest(&a).len(), 64, "a 256-bit hex digest");
}

#[test]
fn bad_arguments_are_refused_clearly() {
    for (args, needle) in [
        (
            &["up", "topology/mass_spring.yaml", "--duration", "-1"][..],
            "duration must be a finite number",
        ),
        (
            &["up", "topology/mass_spring.yaml", "--duration", "nan"][..],
            "duration must be a finite number",
        ),
        (
            &["up", "topology/mass_spring.yaml", "--duration", "soon"][..],
            "is not a number of seconds",
        ),
        (
            &["up", "does/not/exist.yaml"][..],
            "cannot read does/not/exist.yaml",
        ),
        (&["kinds", "demo.pdi"][..], "did you mean `demo.pid`?"),
        (
            &["graph", "topology/mass_spring.yaml", "--format", "png"][..],
            "invalid value 'png'",
        ),
    ] {
        let out = runtime(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            text(&out.stderr).contains(needle),
            "{args:?}: {}",
            text(&out.stderr)
        );
    }
}

#[test]
fn kinds_lists_ports_and_parameters() {
    let out = runtime(&["kinds"]);
    assert!(out.status.success());
    let stdout = text(&out.stdout);
    for needle in [
        "demo.pid",
        "in  setpoint",
        "rt.Scalar",
        "out force",
        "kp",
        "required",
        "limit",
        "default 50.0",
    ] {
        assert!(
            stdout.contains(needle),
            "`{needle}` missing from:\n{stdout}"
        );
    }
    let one = text(&runtime(&["kinds", "demo.setpoint"]).stdout);
    assert!(
        one.contains("demo.setpoint") && !one.contains("demo.pid"),
        "{one}"
    );
}

#[test]
fn graph_writes_dot_and_mermaid() {
    let dot = text(&runtime(&["graph", "tests/fixtures/valid-placement.yaml"]).stdout);
    assert!(
        dot.starts_with("digraph \"fixture\"")
            && dot.contains("\"pid\" -> \"plant\"")
            && dot.contains("style=dashed"),
        "{dot}"
    );
    let mermaid =
        text(&runtime(&["graph", "topology/mass_spring.yaml", "--format", "mermaid"]).stdout);
    assert!(
        mermaid.starts_with("flowchart LR") && mermaid.contains("pid -->"),
        "{mermaid}"
    );
}

#[test]
fn ctrl_c_stops_a_wall_clock_run_cleanly() {
    let child = Command::new(env!("CARGO_BIN_EXE_runtime"))
        .args(["up", "topology/mass_spring.yaml", "--duration", "600"])
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    std::thread::sleep(Duration::from_millis(800));
    let started = Instant::now();
    // SAFETY: sending SIGINT to our own child process.
    let rc = unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    assert_eq!(rc, 0);
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "took {:?} to stop",
        started.elapsed()
    );
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("(Interrupted)") && stdout.contains("pid"),
        "{stdout}"
    );
}

#[test]
fn docs_messages_md_is_the_output_of_runtime_messages() {
    let out = runtime(&["messages"]);
    assert!(out.status.success());
    let doc = std::fs::read_to_string(root().join("docs/messages.md")).expect("docs/messages.md");
    assert!(
        text(&out.stdout) == doc,
        "docs/messages.md is stale: regenerate it with `runtime messages > docs/messages.md`"
    );
}

#[test]
fn node_and_name_mistakes_get_clear_errors() {
    let cases: [(&[&str], &str); 3] = [
        (
            &["node", "topology/mass_spring_nodes.yaml", "--node", "nope"],
            "has no node `nope`; its nodes are: control, setpoint, monitor",
        ),
        (
            &["node", "topology/h2arm_quick.yaml", "--node", "planner"],
            "runs on simulated time",
        ),
        (
            &["up", "topology/mass_spring_nodes.yaml", "--name", "a/b"],
            "--name `a/b`: use 1 to 64 letters",
        ),
    ];
    for (args, expected) in cases {
        let out = runtime(args);
        assert!(!out.status.success(), "{args:?} must fail");
        let stderr = text(&out.stderr);
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn a_recording_killed_mid_run_is_readable_up_to_its_last_chunk() {
    let dir = std::env::temp_dir().join(format!("killed-recording-{}", std::process::id()));
    let path = dir.join("run.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_runtime"))
        .args([
            "up",
            "topology/mass_spring.yaml",
            "--duration",
            "60",
            "--record",
        ])
        .arg(&path)
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start a recording run");
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::fs::metadata(&path).map_or(0, |m| m.len()) < 4 * runtime_core::record::CHUNK_BYTES {
        assert!(Instant::now() < deadline, "the recording never grew");
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    let (messages, complete) = runtime_core::record::read(&path).expect("readable");
    assert!(!complete, "a killed run has no summary");
    assert!(messages.len() > 1000, "only {} messages", messages.len());
    // Complete chunks only: every message decoded, times never go backwards per topic.
    let mut last: std::collections::HashMap<&str, u64> = Default::default();
    for m in &messages {
        assert!(m.json.is_object(), "{m:?}");
        let t = last.entry(&m.topic).or_insert(0);
        assert!(m.log_time >= *t, "time went backwards on {}", m.topic);
        *t = m.log_time;
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_recorded_h2arm_run_gets_its_report() {
    let dir = std::env::temp_dir().join(format!("h2arm-report-{}", std::process::id()));
    let recording = dir.join("run.mcap");
    let out = runtime(&[
        "up",
        "topology/h2arm_quick.yaml",
        "--one-process",
        "--record",
        recording.to_str().expect("utf-8 path"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("report of the run:"), "{stderr}");
    let report = dir.join("report");
    for name in ["error_components", "steps_to_level", "trajectory_xy"] {
        for ext in ["png", "svg"] {
            let f = report.join(format!("{name}.{ext}"));
            let len = std::fs::metadata(&f).map_or(0, |m| m.len());
            assert!(len > 1000, "{} missing or empty", f.display());
        }
    }
    let summary = std::fs::read_to_string(report.join("summary.md")).expect("summary.md");
    let csv = std::fs::read_to_string(report.join("summary.csv")).expect("summary.csv");
    // The table agrees with the study's own: every test set of the quick study, its episodes.
    let evaluated: Vec<&str> = csv.lines().filter(|l| l.starts_with("evaluate,")).collect();
    assert_eq!(evaluated.len(), 4, "{csv}");
    for row in &evaluated {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells[3], "8", "8 test episodes per set: {row}");
    }
    assert!(
        summary.contains("| evaluate | model 1 | 0 | 8 |"),
        "{summary}"
    );
    // And `runtime report` on the file writes the same table.
    let again = dir.join("again");
    let out = runtime(&[
        "report",
        recording.to_str().expect("utf-8"),
        "--out",
        again.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        std::fs::read_to_string(again.join("summary.csv")).expect("csv"),
        csv
    );
    let _ = std::fs::remove_dir_all(dir);
}
