//! Every topology file loads; every malformed fixture is refused with the message and position
//! its `# expect: LINE:COL MESSAGE` line states; hostile files are refused without hanging.

use std::path::Path;

use runtime_core::topology::{self, Carrier, TopologyError};
use system_tests::{load, load_str, root};

fn yaml_files(dir: &Path, prefix: &str) -> Vec<std::path::PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .expect("directory")
        .map(|e| e.expect("entry").path())
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with(prefix) && (name.ends_with(".yaml") || name.ends_with(".yml"))
        })
        .collect();
    files.sort();
    files
}

#[test]
fn every_topology_and_valid_fixture_loads() {
    let mut files = yaml_files(&root().join("topology"), "");
    files.extend(yaml_files(&root().join("tests/fixtures"), "valid-"));
    assert!(
        files.len() >= 4,
        "expected topology files and valid fixtures, found {files:?}"
    );
    let registry = actors::registry();
    for f in files {
        if let Err(e) = topology::load(&f, &registry) {
            panic!("{} should be valid:\n{e}", f.display());
        }
    }
}

#[test]
fn every_invalid_fixture_is_refused_with_its_message_and_position() {
    let files = yaml_files(&root().join("tests/fixtures"), "invalid-");
    assert!(files.len() >= 40, "fixtures missing: {}", files.len());
    let registry = actors::registry();
    for f in files {
        let text = std::fs::read_to_string(&f).expect("fixture");
        let expect = text
            .lines()
            .find_map(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{} has no `# expect:` line", f.display()));
        let (pos, message) = expect
            .split_once(' ')
            .expect("`# expect: LINE:COL MESSAGE`");
        let err = match topology::load(&f, &registry) {
            Ok(_) => panic!("{} was accepted", f.display()),
            Err(e) => e,
        };
        let found = err
            .diagnostics()
            .iter()
            .any(|d| d.pos.to_string() == pos && d.message == message);
        assert!(
            found,
            "{}: expected `{pos} {message}`, got:\n{err}",
            f.display()
        );
        // The rendered error names the file, the position and the message.
        let rendered = err.to_string();
        assert!(
            rendered.contains(&format!("{}:{pos}: {message}", f.display())),
            "{rendered}"
        );
    }
}

fn refused(bytes: &[u8], name: &str) -> String {
    let dir = std::env::temp_dir().join(format!("runtime-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("write");
    let started = std::time::Instant::now();
    let result = topology::load(&path, &actors::registry());
    // Not a timing assertion on performance: a generous bound that catches a hang.
    assert!(
        started.elapsed().as_secs() < 20,
        "{name}: took {:?}",
        started.elapsed()
    );
    match result {
        Ok(_) => panic!("{name} was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn huge_files_are_refused_before_parsing() {
    let mut text = String::from("name: huge\nactors:\n");
    while text.len() < 3 << 20 {
        text.push_str("# padding padding padding padding padding padding padding padding\n");
    }
    let e = refused(text.as_bytes(), "huge.yaml");
    assert!(
        e.contains("huge.yaml:1:1: file is larger than 1024 KiB"),
        "{e}"
    );
}

#[test]
fn binary_files_are_refused() {
    let bytes: Vec<u8> = (0..4096u32).map(|i| (i * 7 + 200) as u8).collect();
    let e = refused(&bytes, "binary.yaml");
    assert!(e.contains("binary.yaml:1:1: file is not UTF-8 text"), "{e}");
    let e = refused(b"name: x\0\0\0actors: {}", "nul.yaml");
    assert!(e.contains("NUL bytes"), "{e}");
}

#[test]
fn deep_nesting_and_wide_alias_expansion_are_refused() {
    let deep = format!(
        "name: deep\nactors: {}{}\n",
        "[".repeat(5000),
        "]".repeat(5000)
    );
    let e = refused(deep.as_bytes(), "deep.yaml");
    assert!(e.contains("deep.yaml:2:"), "{e}");
    // One anchor referenced a quarter of a million times.
    let mut wide = String::from("name: wide\nbase: &b [1, 2, 3, 4, 5, 6, 7, 8]\nactors: [");
    for _ in 0..100_000 {
        wide.push_str("*b,");
    }
    wide.push_str("]\n");
    let e = refused(wide.as_bytes(), "wide.yaml");
    assert!(e.contains("more than 200000 nodes"), "{e}");
}

#[test]
fn a_missing_file_is_an_io_error() {
    match topology::load(Path::new("/nonexistent/topology.yaml"), &actors::registry()) {
        Err(TopologyError::Io { path, .. }) => assert!(path.ends_with("topology.yaml")),
        other => panic!("expected an I/O error, got {other:?}"),
    }
}

#[test]
fn errors_of_one_layer_are_reported_together() {
    let e = load_str(
        "name: many\nactors:\n  a: { kind: demo.setpoint, rate_hz: 0 }\n  b: { kind: demo.setpiont, rate_hz: 1 }\n",
    )
    .expect_err("invalid");
    let d = e.diagnostics();
    assert_eq!(d.len(), 2, "{e}");
    assert_eq!(d[0].pos.to_string(), "3:38");
    assert!(
        d[1].message.contains("did you mean `demo.setpoint`?"),
        "{e}"
    );
}

#[test]
fn placement_decides_the_carrier_of_each_link() {
    let t = load("tests/fixtures/valid-placement.yaml");
    let carrier = |from: &str, to: &str| {
        t.links
            .iter()
            .find(|l| l.from_actor == from && l.to_actor == to)
            .map(|l| l.carrier)
            .unwrap_or_else(|| panic!("no link {from} -> {to}"))
    };
    assert_eq!(carrier("pid", "plant"), Carrier::InProcess, "same node");
    assert_eq!(
        carrier("setpoint", "pid"),
        Carrier::Iceoryx2,
        "same host, other node"
    );
    assert_eq!(carrier("sensor", "shadow"), Carrier::Zenoh, "other host");
    assert_eq!(t.actor("shadow").map(|a| a.node.as_str()), Some("tuning"));
    // Anchors and aliases carry parameters over.
    assert_eq!(
        t.actor("shadow").map(|a| a.params.clone()),
        t.actor("pid").map(|a| a.params.clone()).map(|mut p| {
            p.pos = t.actor("shadow").expect("shadow").params.pos;
            p
        })
    );
}

#[test]
fn defaults_fill_a_minimal_topology() {
    let t = load("tests/fixtures/valid-minimal.yaml");
    assert_eq!(t.seed, 0);
    assert_eq!(t.nodes.len(), 1);
    assert_eq!(t.nodes[0].name, "main");
    assert_eq!(t.hosts[0].name, "local");
    assert_eq!(t.duration, None);
}
