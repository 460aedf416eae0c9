//! `runtime swap`, `runtime rollback` and `runtime keygen` against a running policy that only
//! takes signed weights.

use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use actors::h2arm::gru::{self, ModelSpec, OutputKind};
use rand::SeedableRng;

fn runtime(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_runtime"))
        .args(args)
        .env("NO_COLOR", "1")
        .output()
        .expect("run runtime")
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        // SAFETY: plain syscall on our child's pid.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGINT) };
        let _ = self.0.wait();
    }
}

#[test]
fn weights_are_pushed_signed_refused_unsigned_and_rolled_back() {
    let dir = std::env::temp_dir().join(format!("rt-swap-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let d = |f: &str| dir.join(f).display().to_string();
    let keygen = runtime(&["keygen", "--out", &d("keys")]);
    assert!(keygen.status.success(), "{}", text(&keygen));

    let spec = ModelSpec {
        name: "cdl".into(),
        layers: 1,
        hidden: 8,
        regressor: 3,
        output: OutputKind::Cartesian,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let net = spec.network(&mut rng, &gru::identity(3)).expect("net");
    for v in [1u64, 2] {
        let bytes = spec
            .weights(&net, v)
            .expect("weights")
            .to_safetensors()
            .expect("bytes");
        std::fs::write(dir.join(format!("v{v}.safetensors")), bytes).expect("write");
    }
    let name = format!("swapcli{}", std::process::id());
    let topology = format!(
        "name: {name}\nactors:\n  drill: {{ kind: h2arm.drill, rate_hz: 100 }}\n  policy:\n    kind: gru.policy\n    rate_hz: 100\n    offset_ms: 1\n    params:\n      models: [{{ name: cdl, layers: 1, hidden: 8, regressor: 3, output: cartesian }}]\n      swap: {{ trusted_key: {} }}\nconnections:\n  - drill.setup -> policy.setup\n  - drill.observation -> policy.observation\n",
        d("keys/weights.pub")
    );
    let file = dir.join("policy.yaml");
    std::fs::write(&file, topology).expect("topology");
    let file = file.display().to_string();
    let _run = Running(
        Command::new(env!("CARGO_BIN_EXE_runtime"))
            .args(["up", &file, "--duration", "60"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("runtime up"),
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    while !runtime(&["status", &file, "--wait", "1"]).status.success() {
        assert!(Instant::now() < deadline, "the run never showed its status");
        std::thread::sleep(Duration::from_millis(200));
    }
    let key = d("keys/weights.key");
    let swap = |w: &str, extra: &[&str]| {
        let w = d(w);
        let mut args = vec!["swap", file.as_str(), w.as_str()];
        args.extend_from_slice(extra);
        runtime(&args)
    };

    let unsigned = swap("v1.safetensors", &[]);
    assert!(!unsigned.status.success());
    assert!(
        text(&unsigned).contains("refused") && text(&unsigned).contains("unsigned"),
        "{}",
        text(&unsigned)
    );

    let v1 = swap("v1.safetensors", &["--sign", &key]);
    assert!(v1.status.success(), "{}", text(&v1));
    assert!(
        text(&v1).contains("applied: policy runs cdl v1"),
        "{}",
        text(&v1)
    );

    let v2 = swap("v2.safetensors", &["--sign", &key]);
    assert!(
        text(&v2).contains("applied: policy runs cdl v2"),
        "{}",
        text(&v2)
    );

    let stale = swap("v1.safetensors", &["--sign", &key]);
    assert!(!stale.status.success());
    assert!(text(&stale).contains("not newer"), "{}", text(&stale));

    let back = runtime(&["rollback", &file]);
    assert!(back.status.success(), "{}", text(&back));
    assert!(
        text(&back).contains("runs cdl v1 (was cdl v2)"),
        "{}",
        text(&back)
    );

    let none = runtime(&["rollback", &file, "--wait", "2"]);
    assert!(!none.status.success(), "{}", text(&none));

    let status = runtime(&["status", &file, "--json"]);
    let json: serde_json::Value =
        serde_json::from_str(text(&status).lines().next().unwrap_or("")).expect("json");
    let policy = json["actors"]
        .as_array()
        .and_then(|a| a.iter().find(|x| x["name"] == "policy"))
        .expect("policy")
        .clone();
    assert_eq!(policy["models"]["cdl"], 1, "{policy}");
    assert_eq!(policy["swaps"], 2, "{policy}");
    assert_eq!(policy["refused"], 2, "{policy}");
    let _ = std::fs::remove_dir_all(&dir);
}
