use super::fit::{FitConfig, fit};
use super::*;
use crate::soft_arm::dataset::{Recording, Sample};
use crate::soft_arm::seeded;
use rand::RngExt;

/// A recording of a toy arm whose positions follow the pressures through two first-order lags
/// and a saturating map, driven by a babbling walk: a system with memory, as the real plant.
pub(crate) fn lagged_recording(n: usize, payload_g: f64, seed: u64) -> Recording {
    let mut rng = seeded(seed);
    let (mut tau, mut p, mut q) = ([0.0f64; 6], [0.0f64; 6], [0.0f64; 6]);
    let sag = 0.02 * payload_g / FULL_PAYLOAD_G;
    let mut samples = Vec::with_capacity(n);
    for _ in 0..n {
        let x: [f64; 6] = std::array::from_fn(|i| {
            let a = q[i] / 350.0;
            let b = q[(i + 1) % 6] / 350.0;
            0.1 * (a - 0.5 * b).tanh() - if i == 2 || i == 5 { sag } else { 0.0 }
        });
        for i in 0..6 {
            tau[i] = (tau[i] + rng.random_range(-70.0..70.0)).clamp(0.0, 350.0);
        }
        samples.push(Sample {
            tau_kpa: tau,
            ee: [x[0], x[1], x[2]],
            mid: [x[3], x[4], x[5]],
        });
        for i in 0..6 {
            q[i] += 0.5 * (p[i] - q[i]);
            p[i] += 0.5 * (tau[i] - p[i]);
        }
    }
    Recording { payload_g, samples }
}

#[test]
fn inputs_are_laid_out_as_the_equations_say() {
    let tau: Vec<f32> = (0..12).map(|v| v as f32).collect();
    let x: Vec<f32> = (100..112).map(|v| v as f32).collect();
    let mut out = [0.0; 32];
    let eq2 = ModelSpec::paper(ModelKind::AnnEq2, 1);
    assert_eq!(input_len(&eq2), 1 + 6 + 12);
    write_input(&eq2, 0.5, &tau, &x, &mut out[..19]);
    assert_eq!(out[0], 0.5);
    assert_eq!(
        &out[1..7],
        &tau[6..],
        "eq. 2 holds only the current pressures"
    );
    assert_eq!(&out[7..19], &x[..]);
    let eq3 = ModelSpec::paper(ModelKind::AnnEq3, 1);
    assert_eq!(input_len(&eq3), 1 + 24);
    write_input(&eq3, 0.5, &tau, &x, &mut out[..25]);
    assert_eq!(&out[1..13], &tau[..]);
    assert_eq!(&out[13..25], &x[..]);
    let lstm = ModelSpec::paper(ModelKind::Lstm, 1);
    assert_eq!(input_len(&lstm), 2 * 13);
    write_input(&lstm, 0.5, &tau, &x, &mut out[..26]);
    assert_eq!(out[13], 0.5, "every LSTM step carries the payload");
    assert_eq!(&out[14..20], &tau[6..]);
    assert_eq!(&out[20..26], &x[6..]);
}

#[test]
fn sizes_out_of_range_are_refused() {
    assert_eq!(
        ModelSpec::paper(ModelKind::Lstm, 0).check(),
        Err(SpecError::History)
    );
    assert_eq!(
        ModelSpec::paper(ModelKind::Lstm, 9).check(),
        Err(SpecError::History)
    );
    let mut uneven = ModelSpec::paper(ModelKind::Lstm, 3);
    uneven.hidden = Some(vec![64, 32]);
    assert_eq!(uneven.check(), Err(SpecError::Hidden));
    uneven.kind = ModelKind::AnnEq3;
    assert_eq!(uneven.check(), Ok(()));
    assert_eq!(
        ModelSpec::paper(ModelKind::AnnEq2, 3).architecture(),
        "ann_eq2-T3-64x64-sigmoid"
    );
    assert_eq!(
        ModelSpec::paper(ModelKind::Lstm, 3).architecture(),
        "lstm-T3-1x64"
    );
}

fn quick() -> FitConfig {
    FitConfig {
        max_epochs: 25,
        patience: 10,
        lr_patience: 5,
        batch_size: 32,
        learning_rate: 3e-3,
        ..FitConfig::default()
    }
}

#[test]
fn an_lstm_with_history_beats_persistence_and_its_file_round_trips() {
    let recs = [
        lagged_recording(900, 0.0, 1),
        lagged_recording(900, 165.0, 2),
    ];
    let mut spec = ModelSpec::paper(ModelKind::Lstm, 3);
    spec.hidden = Some(vec![24]);
    let (weights, report) = fit(&spec, &recs, &quick(), &mut seeded(3), 7, |_| {}).expect("fit");
    assert!(
        report.ee_mm.p50 < 0.7 * report.persistence_mm.p50,
        "model {:?} vs persistence {:?}",
        report.ee_mm,
        report.persistence_mm
    );
    assert_eq!(
        report.windows.iter().sum::<usize>(),
        2 * (675 - 4 + 90 - 4 + 135 - 4)
    );
    // The file reads back to the same model; another architecture's reader refuses it.
    let bytes = weights.to_safetensors().expect("save");
    let back = Weights::from_safetensors(&bytes, &spec).expect("load");
    assert_eq!(back.version, 7);
    let mut a = ForwardModel::new(&weights).expect("engine");
    let mut b = ForwardModel::new(&back).expect("engine");
    let s = &recs[0].samples[100..104];
    let taus: Vec<[f64; 6]> = s.iter().map(|v| v.tau_kpa).collect();
    let xs: Vec<[f64; 6]> = s.iter().map(|v| v.x()).collect();
    assert_eq!(a.predict(0.0, &taus, &xs), b.predict(0.0, &taus, &xs));
    assert!(
        a.predict(0.0, &taus[1..], &xs[1..]).is_err(),
        "a short window"
    );
    let mut other = spec.clone();
    other.history = 2;
    let err = Weights::from_safetensors(&bytes, &other).expect_err("wrong history");
    assert!(err.to_string().contains("lstm-T3-1x24"), "{err}");
}

#[test]
fn without_history_an_arm_with_memory_is_predicted_worse() {
    // The toy arm's positions lag the pressures by two filters: a window of one past step
    // cannot see the state that a window of three does (Table I's T = 1 against T = 3).
    let recs = [lagged_recording(900, 0.0, 4)];
    let score = |t| {
        let spec = ModelSpec::paper(ModelKind::AnnEq3, t);
        fit(&spec, &recs, &quick(), &mut seeded(5), 1, |_| {})
            .expect("fit")
            .1
            .ee_mm
            .p50
    };
    let (short, long) = (score(1), score(3));
    assert!(long < 0.8 * short, "T = 1: {short} mm, T = 3: {long} mm");
}
