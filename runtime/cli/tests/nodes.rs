//! Topologies split over several processes on one host: `runtime up` supervising
//! `runtime node` children that talk over iceoryx2.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `runtime up topology/mass_spring_nodes.yaml` under a name of its own, with its log lines
/// (stderr) and output (stdout) streamed into one channel.
fn up(name: &str) -> (Child, Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_runtime"))
        .args(["up", "topology/mass_spring_nodes.yaml", "--name", name])
        .current_dir(root())
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start runtime up");
    let (tx, rx) = channel();
    let stderr = child.stderr.take().expect("stderr");
    let stdout = child.stdout.take().expect("stdout");
    let tx2 = tx.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx2.send(line);
        }
    });
    (child, rx)
}

/// Reads lines until one contains `needle`; returns it, with everything read on the way.
fn wait_for(rx: &Receiver<String>, seen: &mut Vec<String>, needle: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(100)) {
            seen.push(line.clone());
            if line.contains(needle) {
                return line;
            }
        }
    }
    panic!(
        "`{needle}` never appeared; output so far:\n{}",
        seen.join("\n")
    );
}

fn pid_in(line: &str) -> i32 {
    let start = line.find("(pid ").expect("a pid") + 5;
    line[start..]
        .trim_end_matches(')')
        .parse()
        .expect("a numeric pid")
}

fn finish(mut child: Child, rx: &Receiver<String>, seen: &mut Vec<String>) -> bool {
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "the run never ended:\n{}",
            seen.join("\n")
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(100));
    seen.extend(rx.try_iter());
    status.success()
}

fn kill9(pid: i32) {
    // SAFETY: kill(2) with a pid read from the supervisor's log.
    assert_eq!(
        unsafe { libc::kill(pid, libc::SIGKILL) },
        0,
        "kill -9 {pid}"
    );
}

#[test]
fn a_killed_node_is_restarted_and_the_task_still_finishes() {
    let name = format!("kill9-{}", std::process::id());
    let (child, rx) = up(&name);
    let mut seen = Vec::new();
    let control = pid_in(&wait_for(&rx, &mut seen, "node `control` ready"));
    let setpoint = pid_in(&wait_for(&rx, &mut seen, "node `setpoint` ready"));
    wait_for(&rx, &mut seen, "nodes of");
    std::thread::sleep(Duration::from_millis(800));
    kill9(setpoint);
    wait_for(
        &rx,
        &mut seen,
        "node `setpoint` died (signal 9); restarting",
    );
    let successor = pid_in(&wait_for(&rx, &mut seen, "node `setpoint` ready"));
    assert_ne!(successor, setpoint, "a new process must take over");
    // The monitor, in a third process, sees the successor's setpoints: the peers reconnected.
    wait_for(&rx, &mut seen, "setpoint publisher restarted");
    let ok = finish(child, &rx, &mut seen);
    let all = seen.join("\n");
    assert!(ok, "the run must succeed:\n{all}");
    assert!(
        all.contains("episode 2: RMS tracking error"),
        "the task did not finish:\n{all}"
    );
    let restarts = |node: &str| {
        let prefix = format!("node `{node}`: ");
        let line = seen
            .iter()
            .find(|l| l.starts_with(&prefix))
            .unwrap_or_else(|| panic!("no summary line for {node}:\n{all}"));
        line[prefix.len()..].split(' ').next().map(str::to_owned)
    };
    assert_eq!(
        restarts("control").as_deref(),
        Some("0"),
        "the control loop was never restarted"
    );
    assert_eq!(restarts("setpoint").as_deref(), Some("1"));
    // The control loop's process ran through it all and reported its ticks.
    assert!(
        seen.iter()
            .any(|l| l.starts_with("pid ") && l.contains("realtime")),
        "the control node's report is missing:\n{all}"
    );
    assert!(
        all.contains(&format!("node `control` ready (pid {control})")),
        "the control node started once"
    );
}

#[test]
fn leftovers_of_a_killed_run_do_not_break_the_next_one() {
    let name = format!("leftover-{}", std::process::id());
    let (mut child, rx) = up(&name);
    let mut seen = Vec::new();
    let pids: Vec<i32> = ["control", "setpoint", "monitor"]
        .iter()
        .map(|n| pid_in(&wait_for(&rx, &mut seen, &format!("node `{n}` ready"))))
        .collect();
    std::thread::sleep(Duration::from_millis(500));
    // Everything dies at once, without a chance to clean up its shared memory.
    for pid in pids {
        kill9(pid);
    }
    let _ = child.kill();
    let _ = child.wait();

    let (child, rx) = up(&name);
    let mut seen = Vec::new();
    wait_for(&rx, &mut seen, "episode 2: RMS tracking error");
    assert!(finish(child, &rx, &mut seen), "{}", seen.join("\n"));
}

fn runtime(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_runtime"))
        .args(args)
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .output()
        .expect("run the runtime binary")
}

fn stdout_of(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn digest_of(stdout: &str) -> String {
    let lines: Vec<&str> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("trace digest: "))
        .collect();
    assert_eq!(lines.len(), 1, "one digest line expected in:\n{stdout}");
    lines[0].to_owned()
}

#[test]
fn a_lockstep_run_over_three_processes_repeats_its_digest() {
    let run = |name: &str| {
        let out = runtime(&[
            "up",
            "topology/mass_spring_nodes.yaml",
            "--sim",
            "--duration",
            "3",
            "--name",
            name,
        ]);
        let stdout = stdout_of(&out);
        assert!(
            stdout.contains("lockstep rounds"),
            "not a lockstep run:\n{stdout}"
        );
        digest_of(&stdout)
    };
    let pid = std::process::id();
    let first = run(&format!("lockstep-a-{pid}"));
    assert_eq!(first, run(&format!("lockstep-b-{pid}")));
    assert_ne!(first.len(), 0);
    // Two copies at once under different names do not hear each other: each repeats the
    // digest of the run alone (topic names, not the digest, carry the topology's name).
    let (c, d) = std::thread::scope(|s| {
        let c = s.spawn(|| run(&format!("lockstep-c-{pid}")));
        let d = s.spawn(|| run(&format!("lockstep-d-{pid}")));
        (c.join().expect("copy c"), d.join().expect("copy d"))
    });
    assert_eq!((c.as_str(), d.as_str()), (first.as_str(), first.as_str()));
}

/// The study table without the columns that include measured wall-clock time: controller,
/// noise, episodes, success, steps and success by corner.
fn study_rows(stdout: &str) -> Vec<String> {
    stdout
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| ---"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').collect();
            [1, 2, 3, 4, 5, 9]
                .iter()
                .map(|&i| cells.get(i).copied().unwrap_or("?"))
                .collect::<Vec<_>>()
                .join("|")
        })
        .collect()
}

#[test]
fn h2arm_over_three_processes_matches_one_process() {
    let name = format!("h2arm-split-{}", std::process::id());
    let split = stdout_of(&runtime(&[
        "up",
        "topology/h2arm_quick.yaml",
        "--name",
        &name,
    ]));
    assert!(
        split.contains("lockstep rounds"),
        "not split over processes:\n{split}"
    );
    let one = stdout_of(&runtime(&[
        "up",
        "topology/h2arm_quick.yaml",
        "--one-process",
        "--name",
        &name,
    ]));
    let (split_rows, one_rows) = (study_rows(&split), study_rows(&one));
    assert!(split_rows.len() >= 6, "no study table in:\n{split}");
    assert_eq!(
        split_rows, one_rows,
        "the study must reach the same results"
    );
}

#[test]
fn ctrl_c_stops_every_node_in_reverse_order() {
    let name = format!("ctrlc-{}", std::process::id());
    let (child, rx) = up(&name);
    let mut seen = Vec::new();
    let pids: Vec<i32> = ["control", "setpoint", "monitor"]
        .iter()
        .map(|n| pid_in(&wait_for(&rx, &mut seen, &format!("node `{n}` ready"))))
        .collect();
    wait_for(&rx, &mut seen, "nodes of");
    // SAFETY: SIGINT to the supervisor we started, as a terminal's Ctrl-C would.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    assert!(finish(child, &rx, &mut seen), "{}", seen.join("\n"));
    let all = seen.join("\n");
    for n in ["monitor", "setpoint", "control"] {
        assert!(
            all.contains(&format!("node `{n}`: 0 restart(s); stopped (exit code 0)")),
            "{n} did not stop cleanly:\n{all}"
        );
    }
    // Each node ran its stop hooks and printed its report, the last started first.
    let report_row = |actor: &str| {
        seen.iter()
            .position(|l| l.starts_with(&format!("{actor} ")))
            .unwrap_or_else(|| panic!("no report row for {actor}:\n{all}"))
    };
    assert!(report_row("monitor") < report_row("setpoint"), "{all}");
    assert!(report_row("setpoint") < report_row("plant"), "{all}");
    assert_eq!(
        seen.iter().filter(|l| l.contains("(Interrupted)")).count(),
        3,
        "{all}"
    );
    for pid in pids {
        // SAFETY: signal 0 only checks whether the process still exists.
        assert_ne!(
            unsafe { libc::kill(pid, 0) },
            0,
            "node process {pid} outlived the run"
        );
    }
}

/// A client in another language (Python, iceoryx2's bindings) reads a running topology's topic
/// from the documented layouts. Runs where `RUNTIME_TEST_PYTHON` names a Python with `iceoryx2`
/// installed (`.ci/run` sets one up).
#[test]
fn a_python_client_subscribes_to_a_running_topology() {
    let Ok(python) = std::env::var("RUNTIME_TEST_PYTHON") else {
        eprintln!("RUNTIME_TEST_PYTHON is not set: the Python client test did not run");
        return;
    };
    let name = format!("python-{}", std::process::id());
    let (child, rx) = up(&name);
    let mut seen = Vec::new();
    wait_for(&rx, &mut seen, "nodes of");
    let out = Command::new(python)
        .args([
            "docs/examples/subscribe.py",
            &name,
            "sensor",
            "measurement",
            "20",
        ])
        .current_dir(root())
        .output()
        .expect("run the Python client");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let values: Vec<f64> = stdout
        .lines()
        .filter_map(|l| l.rsplit(' ').next()?.parse().ok())
        .collect();
    assert_eq!(values.len(), 20, "{stdout}");
    // Positions of the mass near its ±0.5 m setpoints, not garbage from a wrong layout.
    assert!(values.iter().all(|v| v.abs() < 1.0), "{stdout}");
    let seqs: Vec<u64> = stdout
        .lines()
        .filter_map(|l| l.split(' ').nth(1)?.parse().ok())
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "sequence must increase: {stdout}"
    );
    assert!(finish(child, &rx, &mut seen));
}

/// `runtime status` finds a running topology's three node processes over iceoryx2 and shows
/// each actor's rate and tick times; once the run is over, it says the topology is not running.
#[test]
fn status_shows_every_node_of_a_running_topology() {
    let name = format!("status-{}", std::process::id());
    let (child, rx) = up(&name);
    let mut seen = Vec::new();
    wait_for(&rx, &mut seen, "nodes of");
    std::thread::sleep(Duration::from_millis(1200));
    let file = "topology/mass_spring_nodes.yaml";
    let out = runtime(&["status", file, "--name", &name, "--json"]);
    let json = stdout_of(&out);
    let nodes: Vec<serde_json::Value> = json
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let names: Vec<&str> = nodes.iter().filter_map(|n| n["node"].as_str()).collect();
    assert_eq!(names, ["control", "monitor", "setpoint"], "{json}");
    let control = &nodes[0];
    let actor = |n: &str| {
        control["actors"]
            .as_array()
            .and_then(|a| a.iter().find(|x| x["name"] == n))
            .unwrap_or_else(|| panic!("no {n} in {control}"))
    };
    assert_eq!(actor("pid")["class"], "realtime");
    assert!(
        actor("plant")["ticks"].as_u64().unwrap_or(0) > 100,
        "{control}"
    );
    assert!(
        actor("plant")["rate_hz"].as_f64().unwrap_or(0.0) > 50.0,
        "{control}"
    );
    assert!(actor("pid")["tick_p99_us"].as_f64().is_some(), "{control}");
    assert_eq!(actor("sensor")["trigger"], "on truth");

    // The table, for people: a header and a row per actor.
    let table = stdout_of(&runtime(&["status", "--wait", "1"]));
    assert!(
        table.contains(&format!("{name} · node control on local")),
        "{table}"
    );
    assert!(
        table.contains("p99 µs") && table.contains("misses") && table.contains("swaps"),
        "{table}"
    );
    assert!(
        table.lines().any(|l| l.trim_start().starts_with("pid ")),
        "{table}"
    );

    assert!(finish(child, &rx, &mut seen), "{}", seen.join("\n"));
    let after = runtime(&["status", file, "--name", &name, "--wait", "1"]);
    assert!(!after.status.success());
    let text = String::from_utf8_lossy(&after.stdout);
    assert!(text.contains("is not running"), "{text}");
}
