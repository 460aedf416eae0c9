//! Recordings: a deterministic run recorded to MCAP and read back with the mcap crate.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use runtime_core::exec::replay::Replay;
use runtime_core::exec::{RunOptions, sim};
use runtime_core::record::{self, Recorder};
use runtime_core::transport::Tap;
use system_tests::{Probe, load};

#[test]
fn a_recorded_run_reads_back_with_its_channels_schemas_and_counts() {
    let t = load("topology/mass_spring.yaml");
    let registry = actors::registry();
    let dir = std::env::temp_dir().join(format!("record-test-{}", std::process::id()));
    let path = dir.join("run.mcap");
    let recorder = Recorder::create(&path, record::codecs(&registry), None).expect("recorder");
    let probe = Probe::new();
    let options = RunOptions {
        taps: vec![
            recorder.clone() as Arc<dyn Tap>,
            probe.clone() as Arc<dyn Tap>,
        ],
        ..RunOptions::for_duration(Duration::from_secs(2))
    };
    sim::run(&t, &registry, &options).expect("run");
    let written = recorder.finish().expect("finish");

    // What was published, per topic.
    let mut published: BTreeMap<String, u64> = BTreeMap::new();
    for r in probe.all() {
        *published
            .entry(format!("/{}/{}", r.actor, r.port))
            .or_default() += 1;
    }
    assert_eq!(written, published.values().sum::<u64>());

    // The file as the mcap crate sees it: complete, with a summary.
    let bytes = std::fs::read(&path).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("a finished file has a summary");
    let counts: BTreeMap<String, u64> = summary
        .channels
        .values()
        .map(|c| {
            let n = summary
                .stats
                .as_ref()
                .and_then(|s| s.channel_message_counts.get(&c.id).copied())
                .unwrap_or(0);
            (c.topic.clone(), n)
        })
        .collect();
    assert_eq!(counts, published, "channels and their message counts");
    for c in summary.channels.values() {
        assert_eq!(c.message_encoding, "json");
        let schema = c.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert!(schema.name.starts_with("rt."), "{}", schema.name);
    }

    // Every message decodes, and has what its schema requires.
    let mut seen = 0;
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        let schema: serde_json::Value =
            serde_json::from_slice(&m.channel.schema.as_ref().expect("schema").data)
                .expect("schema is JSON");
        let msg: serde_json::Value = serde_json::from_slice(&m.data).expect("message is JSON");
        for field in schema["required"].as_array().expect("required fields") {
            let field = field.as_str().expect("field name");
            assert!(
                msg.get(field).is_some(),
                "{} lacks `{field}`: {msg}",
                m.channel.topic
            );
        }
        assert_eq!(
            m.log_time,
            msg["header"]["stamp_ns"].as_u64().expect("stamp")
        );
        seen += 1;
    }
    assert_eq!(seen, written);
    let (read, complete) = record::read(&path).expect("read back");
    assert!(complete);
    assert_eq!(read.len() as u64, written);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn replaying_a_recording_repeats_the_live_runs_digest() {
    let t = load("topology/mass_spring.yaml");
    let registry = actors::registry();
    let dir = std::env::temp_dir().join(format!("replay-test-{}", std::process::id()));
    let path = dir.join("live.mcap");
    let recorder = Recorder::create(&path, record::codecs(&registry), None).expect("recorder");
    recorder.wait_when_full();
    let options = RunOptions {
        taps: vec![recorder.clone() as Arc<dyn Tap>],
        ..RunOptions::for_duration(Duration::from_secs(3))
    };
    let live = sim::run(&t, &registry, &options).expect("live run");
    recorder.finish().expect("finish");
    let (messages, complete) = record::read(&path).expect("read");
    assert!(complete);

    // The plant and the setpoint generator come from the recording; sensor, PID and monitor
    // run for real on what they replay.
    let names = ["plant".to_owned(), "setpoint".to_owned()];
    let replay = Replay::new(&t, &messages, Some(&names), &registry).expect("replay");
    assert_eq!(replay.actors(), ["plant", "setpoint"]);
    let options = RunOptions {
        replay: Some(Arc::new(replay)),
        ..RunOptions::for_duration(Duration::from_secs(3))
    };
    let replayed = sim::run(&t, &registry, &options).expect("replayed run");
    assert_eq!(replayed.digest, live.digest);
    assert_eq!(replayed.messages, live.messages);

    // Change one recorded value: the digest must notice.
    let mut tampered = messages.clone();
    let m = tampered
        .iter_mut()
        .find(|m| m.topic == "/plant/position")
        .expect("a plant message");
    m.json["value"] = serde_json::json!(123.0);
    let replay = Replay::new(&t, &tampered, Some(&names), &registry).expect("replay");
    let options = RunOptions {
        replay: Some(Arc::new(replay)),
        ..RunOptions::for_duration(Duration::from_secs(3))
    };
    let changed = sim::run(&t, &registry, &options).expect("tampered run");
    assert_ne!(changed.digest, live.digest);

    // Event-driven actors cannot be replaced.
    let err = Replay::new(&t, &messages, Some(&["sensor".to_owned()]), &registry)
        .expect_err("sensor is event-driven");
    assert!(err.contains("only periodic"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}
