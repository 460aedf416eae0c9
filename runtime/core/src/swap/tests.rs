//! The hot-swap protocol on a tiny model, deterministic (inline loader), one case per refusal.

use std::sync::Arc;

use super::offer::{self, write_f32};
use super::*;
use crate::actor::RunControl;
use crate::clock::Clock;
use crate::message::Blob;
use crate::port::PortSpec;
use crate::transport::inproc::InProcess;
use crate::transport::{InputMode, TopicKey, Transport};

/// y = w·x + b, element-wise, over 2 values.
struct Affine {
    w: [f32; 2],
    b: [f32; 2],
}

const ARCH: &str = "affine 2";

const PORTS: &[PortSpec] = &[
    PortSpec::blob_input("weights", InputMode::Queue(16), "offers"),
    PortSpec::output::<SwapEvent>("swaps", "events"),
];

fn build_affine(_slot: usize, bytes: &[u8]) -> Result<Affine, String> {
    let t = offer::tensors_f32(bytes).map_err(|e| e.to_string())?;
    let get = |n: &str| -> Result<[f32; 2], String> {
        let (shape, v) = t.get(n).ok_or(format!("tensor `{n}` missing"))?;
        if shape != &[2] {
            return Err(format!("tensor `{n}`: shape {shape:?}, expected [2]"));
        }
        if !v.iter().all(|x| x.is_finite()) {
            return Err(format!("tensor `{n}`: non-finite values"));
        }
        Ok([v[0], v[1]])
    };
    Ok(Affine {
        w: get("w")?,
        b: get("b")?,
    })
}

fn weights(version: u64, w: [f32; 2], b: [f32; 2]) -> Vec<u8> {
    let v = version.to_string();
    let raw = write_f32(
        &[("w", vec![2], &w), ("b", vec![2], &b)],
        &[("model", "arm"), ("architecture", ARCH), ("version", &v)],
    );
    seal(&raw, None, None).expect("seal")
}

struct Rig {
    swap: HotSwap<Affine>,
    ctx: Context,
    offers: Box<dyn crate::transport::Sender<Blob>>,
    events: Box<dyn crate::transport::Receiver<SwapEvent>>,
}

impl Rig {
    /// A deterministic rig: the loader runs inline.
    fn new(config: SwapConfig) -> Self {
        Self::on(config, Clock::sim())
    }

    /// A rig on `clock` (wall: the loader on its own thread).
    fn on(config: SwapConfig, clock: Clock) -> Self {
        let t = InProcess::new();
        let key = TopicKey::new("t", "trainer", "weights");
        let mut ports = Ports::for_test(
            "t",
            "policy",
            PORTS,
            &[("weights", key.clone())],
            t.clone(),
            clock.clone(),
        );
        let swap = HotSwap::new(
            &mut ports,
            "weights",
            Some("swaps"),
            vec![ModelSlot {
                name: "arm".into(),
                architecture: ARCH.into(),
            }],
            &config,
            2,
            Box::new(build_affine),
        )
        .expect("hot swap");
        let offers = t.blob_publisher(&key).expect("publisher");
        let events = t
            .subscriber::<SwapEvent>(
                &TopicKey::new("t", "policy", "swaps"),
                InputMode::Queue(64),
                None,
            )
            .expect("events");
        let ctx = Context::new("policy", 1, clock, None, Arc::new(RunControl::default()));
        let mut rig = Self {
            swap,
            ctx,
            offers,
            events,
        };
        rig.swap.start(&rig.ctx).expect("start");
        rig
    }

    fn offer(&mut self, bytes: Vec<u8>) {
        self.offers
            .send(&Blob::new("safetensors", bytes))
            .expect("send");
    }

    /// One tick on input x: boundary, act; returns the action (None: no valid action).
    fn tick(&mut self, x: [f64; 2]) -> Option<[f64; 2]> {
        self.swap.boundary(&mut self.ctx).expect("boundary");
        let mut out = [0.0; 2];
        let acted = self
            .swap
            .act(&mut self.ctx, 0, &mut out, |m, o| {
                for i in 0..2 {
                    o[i] = f64::from(m.w[i]) * x[i] + f64::from(m.b[i]);
                }
            })
            .expect("act");
        self.ctx.count_tick();
        matches!(acted, Acted::Fresh | Acted::RolledBack).then_some(out)
    }

    fn events(&mut self) -> Vec<SwapEvent> {
        std::iter::from_fn(|| self.events.try_recv()).collect()
    }
}

#[test]
fn a_swap_changes_the_action_exactly_at_the_next_tick_boundary() {
    let mut rig = Rig::new(SwapConfig::default());
    assert_eq!(rig.tick([1.0, 1.0]), None, "no model yet");
    rig.offer(weights(1, [1.0, 1.0], [0.0, 0.0]));
    assert_eq!(rig.tick([1.0, 2.0]), Some([1.0, 2.0]));
    assert_eq!(rig.tick([1.0, 2.0]), Some([1.0, 2.0]));
    rig.offer(weights(2, [2.0, 2.0], [0.5, 0.5]));
    assert_eq!(
        rig.tick([1.0, 2.0]),
        Some([2.5, 4.5]),
        "tick 3 runs version 2"
    );
    let e = rig.events();
    assert_eq!(e.len(), 2);
    assert_eq!(
        (e[0].kind, e[0].version, e[0].tick),
        (SwapEvent::APPLIED, 1, 1)
    );
    assert_eq!(
        (
            e[1].kind,
            e[1].version,
            e[1].previous,
            e[1].tick,
            e[1].latency_ns
        ),
        (SwapEvent::APPLIED, 2, 1, 3, 0)
    );
    // Accepted and swapped within one boundary (the loader runs inline).
    assert_eq!((e[0].boundaries, e[1].boundaries), (0, 0));
    assert_eq!(rig.swap.version(0), 2);
}

/// With the loader on its own thread, a model is swapped in at the first tick boundary after
/// it was accepted, however many boundaries the loader took to check it.
#[test]
fn a_model_from_the_loader_thread_is_swapped_at_the_first_boundary_after_acceptance() {
    let mut rig = Rig::on(SwapConfig::default(), Clock::wall());
    for v in 1..=3u64 {
        rig.offer(weights(v, [1.0, 1.0], [0.0, 0.0]));
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
        let mut ticks = 0u64;
        while rig.swap.version(0) != v {
            assert!(
                std::time::Instant::now() < deadline,
                "version {v} never came"
            );
            rig.tick([1.0, 1.0]);
            ticks += 1;
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        let e = rig.events();
        let applied: Vec<_> = e.iter().filter(|e| e.kind == SwapEvent::APPLIED).collect();
        assert_eq!(applied.len(), 1, "{e:?}");
        assert_eq!(applied[0].version, v);
        assert_eq!(applied[0].boundaries, 1, "after {ticks} ticks: {e:?}");
        assert!(applied[0].latency_ns > 0);
    }
    rig.swap.stop();
}

/// Each bad offer is refused with its own reason while version 1 keeps acting.
#[test]
fn every_kind_of_bad_offer_is_refused_and_the_old_model_keeps_running() {
    let dir = std::env::temp_dir().join(format!("rt-swap-keys-{}", std::process::id()));
    let (_, trusted) = keys::write_pair(&dir).expect("keys");
    let other = keys::generate().expect("other key").0;
    let other = SigningKey::from_pem(&other).expect("other");
    let signing = SigningKey::read(&dir.join("weights.key")).expect("key");
    let config = SwapConfig {
        trusted_key: Some(trusted),
        ..Default::default()
    };
    let mut rig = Rig::new(config);
    let sign = |b: Vec<u8>, k: &SigningKey| seal(&b, None, Some(k)).expect("sign");
    rig.offer(sign(weights(1, [1.0, 1.0], [0.0, 0.0]), &signing));
    assert_eq!(rig.tick([1.0, 1.0]), Some([1.0, 1.0]));
    rig.events();

    let good = sign(weights(5, [3.0, 3.0], [0.0, 0.0]), &signing);
    let mut corrupted = good.clone();
    let last = corrupted.len() - 1;
    corrupted[last] ^= 0x40;
    let wrong_shape = {
        let raw = write_f32(
            &[
                ("w", vec![3], &[1.0, 1.0, 1.0]),
                ("b", vec![2], &[0.0, 0.0]),
            ],
            &[("model", "arm"), ("architecture", ARCH), ("version", "5")],
        );
        sign(raw, &signing)
    };
    let wrong_arch = {
        let raw = write_f32(
            &[("w", vec![2], &[1.0, 1.0]), ("b", vec![2], &[0.0, 0.0])],
            &[
                ("model", "arm"),
                ("architecture", "affine 3"),
                ("version", "5"),
            ],
        );
        sign(raw, &signing)
    };
    let nan = sign(weights(5, [f32::NAN, 1.0], [0.0, 0.0]), &signing);
    let unsigned = weights(5, [3.0, 3.0], [0.0, 0.0]);
    let badly_signed = sign(weights(5, [3.0, 3.0], [0.0, 0.0]), &other);
    let older = sign(weights(1, [3.0, 3.0], [0.0, 0.0]), &signing);
    let cases: Vec<(&str, Vec<u8>, u64)> = vec![
        ("truncated", good[..good.len() - 5].to_vec(), 1),
        ("corrupted", corrupted, 3),
        ("wrong shape", wrong_shape, 9),
        ("wrong architecture", wrong_arch, 7),
        ("NaN-bearing", nan, 9),
        ("unsigned", unsigned, 4),
        ("badly signed", badly_signed, 5),
        ("not newer", older, 8),
        ("garbage", b"\x10\0\0\0\0\0\0\0{not json at all".to_vec(), 1),
    ];
    for (what, bytes, code) in cases {
        rig.offer(bytes);
        assert_eq!(
            rig.tick([1.0, 1.0]),
            Some([1.0, 1.0]),
            "{what}: version 1 acts"
        );
        let e = rig.events();
        assert_eq!(e.len(), 1, "{what}: one event");
        assert_eq!(
            (e[0].kind, e[0].reason),
            (SwapEvent::REFUSED, code),
            "{what}"
        );
        assert_eq!(rig.swap.version(0), 1, "{what}");
    }
    rig.offer(good);
    assert_eq!(
        rig.tick([1.0, 1.0]),
        Some([3.0, 3.0]),
        "the good offer is taken"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_bad_action_rolls_back_within_the_same_tick() {
    let mut rig = Rig::new(SwapConfig {
        action_limit: Some(10.0),
        ..Default::default()
    });
    rig.offer(weights(1, [1.0, 1.0], [0.0, 0.0]));
    assert_eq!(rig.tick([2.0, 2.0]), Some([2.0, 2.0]));
    rig.offer(weights(2, [100.0, 1.0], [0.0, 0.0]));
    assert_eq!(
        rig.tick([2.0, 2.0]),
        Some([2.0, 2.0]),
        "v2 acts out of bounds: v1's action"
    );
    assert_eq!(rig.swap.version(0), 1);
    let kinds: Vec<(u64, u64, u64)> = rig
        .events()
        .iter()
        .map(|e| (e.kind, e.version, e.previous))
        .collect();
    assert_eq!(
        kinds,
        vec![
            (SwapEvent::APPLIED, 1, 0),
            (SwapEvent::APPLIED, 2, 1),
            (SwapEvent::AUTO_ROLLED_BACK, 1, 2)
        ]
    );
    // Without a previous model a bad action is not sent at all.
    let mut alone = Rig::new(SwapConfig {
        action_limit: Some(10.0),
        ..Default::default()
    });
    alone.offer(weights(1, [100.0, 1.0], [0.0, 0.0]));
    assert_eq!(alone.tick([2.0, 2.0]), None);
}

#[test]
fn a_requested_rollback_returns_to_the_previous_version() {
    let mut rig = Rig::new(SwapConfig::default());
    rig.offer(weights(1, [1.0, 1.0], [0.0, 0.0]));
    rig.tick([1.0, 1.0]);
    rig.swap.shared.request_rollback(0);
    rig.tick([1.0, 1.0]);
    rig.offer(weights(2, [2.0, 2.0], [0.0, 0.0]));
    assert_eq!(rig.tick([1.0, 1.0]), Some([2.0, 2.0]));
    rig.swap.shared.request_rollback(0);
    assert_eq!(rig.tick([1.0, 1.0]), Some([1.0, 1.0]));
    let kinds: Vec<u64> = rig.events().iter().map(|e| e.kind).collect();
    assert_eq!(
        kinds,
        vec![
            SwapEvent::APPLIED,
            SwapEvent::NO_PREVIOUS,
            SwapEvent::APPLIED,
            SwapEvent::ROLLED_BACK
        ]
    );
    // The rolled-back version cannot come back by being offered again.
    rig.offer(weights(2, [2.0, 2.0], [0.0, 0.0]));
    assert_eq!(rig.tick([1.0, 1.0]), Some([1.0, 1.0]));
}

#[test]
fn shadow_mode_promotes_a_close_candidate_and_refuses_a_diverging_one() {
    let mut rig = Rig::new(SwapConfig {
        shadow_ticks: 3,
        max_difference: Some(0.5),
        ..Default::default()
    });
    rig.offer(weights(1, [1.0, 1.0], [0.0, 0.0]));
    rig.tick([1.0, 1.0]);
    rig.offer(weights(2, [1.0, 1.0], [0.25, 0.0]));
    for k in 0..3 {
        assert_eq!(
            rig.tick([1.0, 1.0]),
            Some([1.0, 1.0]),
            "shadow tick {k}: v1 acts"
        );
    }
    assert_eq!(
        rig.tick([1.0, 1.0]),
        Some([1.25, 1.0]),
        "v2 acts after 3 shadow ticks"
    );
    rig.offer(weights(3, [1.0, 1.0], [0.0, 2.0]));
    assert_eq!(rig.tick([1.0, 1.0]), Some([1.25, 1.0]));
    assert!(
        !rig.swap.in_shadow(0),
        "diverging candidate dropped at once"
    );
    let e: Vec<(u64, u64, u64)> = rig
        .events()
        .iter()
        .map(|e| (e.kind, e.version, e.tick))
        .collect();
    assert_eq!(
        e,
        vec![
            (SwapEvent::APPLIED, 1, 0),
            (SwapEvent::SHADOW, 2, 1),
            (SwapEvent::APPLIED, 2, 4),
            (SwapEvent::SHADOW, 3, 5),
            (SwapEvent::REFUSED, 3, 5),
        ]
    );
}

#[test]
fn offers_name_what_they_are_and_seal_is_stable() {
    let w = weights(4, [1.0, 2.0], [3.0, 4.0]);
    let o = offer::inspect(&w, None).expect("inspect");
    assert_eq!(
        (
            o.model.as_str(),
            o.architecture.as_str(),
            o.version,
            o.signed
        ),
        ("arm", ARCH, 4, false)
    );
    assert_eq!(
        seal(&w, None, None).expect("reseal"),
        w,
        "sealing twice changes nothing"
    );
    let t = offer::tensors_f32(&w).expect("tensors");
    assert_eq!(t["b"], (vec![2], vec![3.0, 4.0]));
}

#[test]
fn a_trainer_signer_signs_what_a_trusting_policy_takes() {
    let dir = std::env::temp_dir().join(format!("rt-swap-signer-{}", std::process::id()));
    let (key, public) = keys::write_pair(&dir).expect("keys");
    let trusted = TrustedKey::read(&public).expect("public key");
    let signer = Signer::new(Some(&key)).expect("signer");
    let signed = signer
        .sign(weights(3, [1.0, 1.0], [0.0, 0.0]))
        .expect("sign");
    assert!(
        offer::inspect(&signed, Some(&trusted))
            .expect("trusted")
            .signed
    );
    let plain = Signer::new(None).expect("no key");
    let unsigned = plain
        .sign(weights(3, [1.0, 1.0], [0.0, 0.0]))
        .expect("as is");
    assert_eq!(
        offer::inspect(&unsigned, Some(&trusted)).map(|o| o.signed),
        Err(Refusal::Unsigned(trusted.name().to_owned()))
    );
    assert!(Signer::new(Some(&dir.join("missing.key"))).is_err());
    let _ = std::fs::remove_dir_all(dir);
}

/// The wall-clock path: the loader on its own thread takes thousands of offers while a loop
/// ticks as fast as it can; every action is exactly the one of a whole model (w = b = version),
/// and versions only go forward.
#[test]
fn thousands_of_offers_through_the_loader_thread_never_tear_an_action() {
    const OFFERS: u64 = 2000;
    let rig = Rig::on(SwapConfig::default(), Clock::wall());
    let (mut swap, mut ctx, mut offers) = (rig.swap, rig.ctx, rig.offers);
    let files: Vec<Vec<u8>> = (1..=OFFERS)
        .map(|v| weights(v, [v as f32; 2], [v as f32; 2]))
        .collect();
    let sender = std::thread::spawn(move || {
        for f in files {
            // The queue holds 16 and drops the oldest when full; the newest always arrives.
            offers.send(&Blob::new("safetensors", f)).expect("send");
            std::thread::sleep(std::time::Duration::from_micros(50));
        }
    });
    let (mut last, mut swaps) = (0.0, 0u64);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while last < OFFERS as f64 {
        assert!(
            std::time::Instant::now() < deadline,
            "stuck at version {last}"
        );
        swap.boundary(&mut ctx).expect("boundary");
        let mut out = [0.0; 2];
        if swap
            .act(&mut ctx, 0, &mut out, |m, o| {
                for (i, v) in o.iter_mut().enumerate() {
                    *v = f64::from(m.w[i]) + f64::from(m.b[i]);
                }
            })
            .expect("act")
            == Acted::Fresh
        {
            let v = out[0] / 2.0;
            assert_eq!(out, [2.0 * v; 2], "a whole model");
            assert!(v >= last, "versions go forward: {last} then {v}");
            if v > last {
                swaps += 1;
            }
            last = v;
        }
    }
    sender.join().expect("sender");
    swap.stop();
    assert!(swaps > 10, "many swaps were seen: {swaps}");
}
