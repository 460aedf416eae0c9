use std::ops::Range;

use super::train::{
    ConvTraining, Drives, Inputs, SeqTraining, TrainParams, features, predict_conv, predict_seq,
    truth,
};
use super::*;
use crate::ground_robot::{gaussian, seeded};

const BEAMS: usize = 64;

/// Synthetic drives: a heading θ random-walks; each scan is a bump of range toward θ; the
/// class is θ three scans earlier, quantised — a label the current scan alone only nearly
/// gives, as the driver's reaction delay makes it.
fn drives(runs: usize, len: usize, seed: u64) -> (Vec<f32>, Vec<usize>, Vec<Range<usize>>) {
    let mut rng = seeded(seed);
    let (mut scans, mut classes, mut ranges) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..runs {
        let start = classes.len();
        let mut theta: Vec<f64> = vec![0.0; 3];
        for _ in 0..len {
            let last = *theta.last().expect("a heading");
            theta.push((last + 0.25 * gaussian(&mut rng)).clamp(-1.0, 1.0));
            let now = *theta.last().expect("a heading");
            for b in 0..BEAMS {
                let a = -1.2 + 2.4 * b as f64 / (BEAMS - 1) as f64;
                let r = 0.5 + 0.4 * (-(a - now).powi(2) / 0.1).exp() + 0.02 * gaussian(&mut rng);
                scans.push(r.clamp(0.0, 1.0) as f32);
            }
            let delayed = theta[theta.len() - 4];
            let class = ((delayed + 1.0) / 2.0 * (CLASSES - 1) as f64).round() as usize;
            classes.push(class.min(CLASSES - 1));
        }
        ranges.push(start..classes.len());
    }
    (scans, classes, ranges)
}

fn small_net() -> NetParams {
    NetParams {
        channels: vec![4, 8],
        kernel: 5,
        stride: 2,
        pool: 2,
        features: 16,
        hidden: 16,
    }
}

#[test]
fn normalise_refuses_wrong_lengths_and_non_distances_before_writing() {
    let mut out = [7.0f32; 4];
    assert_eq!(
        normalise(&[1.0; 3], 10.0, &mut out),
        Err(ScanError::Length {
            expected: 4,
            got: 3
        })
    );
    assert!(matches!(
        normalise(&[1.0, f32::NAN, 1.0, 1.0], 10.0, &mut out),
        Err(ScanError::Range { beam: 1, .. })
    ));
    assert!(matches!(
        normalise(&[1.0, 1.0, -0.5, 1.0], 10.0, &mut out),
        Err(ScanError::Range { beam: 2, .. })
    ));
    assert_eq!(out, [7.0; 4], "a refused scan writes nothing");
    normalise(&[5.0, 0.0, 20.0, 2.5], 10.0, &mut out).expect("a good scan");
    assert_eq!(
        out,
        [0.5, 1.0, 1.0, 0.25],
        "dropouts and far ranges read as the maximum"
    );
}

#[test]
fn scores_count_right_classes_and_class_errors() {
    let s = Score::of(&[5, 5, 7, 2], &[5, 6, 5, 2]);
    assert_eq!(s.accuracy, 0.5);
    assert!((s.rmse - (5.0f64 / 4.0).sqrt()).abs() < 1e-12);
    assert_eq!(argmax(&[0.0, 2.0, 2.0, -1.0]), 1);
}

#[test]
fn the_convnet_and_lstm_train_above_chance_and_the_policy_runs_what_was_trained() {
    let (scans, classes, runs) = drives(6, 120, 1);
    let (train_runs, test_runs) = runs.split_at(4);
    let d = Drives {
        scans: &scans,
        beams: BEAMS,
        classes: &classes,
        runs: train_runs,
    };
    let p = TrainParams {
        epochs: 40,
        seq_epochs: 30,
        batch: 32,
        streams: 4,
        stream: 60,
        window: 10,
        learning_rate: 3e-3,
        patience: 40,
        ..TrainParams::default()
    };
    let net = small_net();
    let mut rng = seeded(2);
    let mut conv = ConvTraining::new(&d, &net, &p, &mut rng).expect("conv");
    let mut first = None;
    loop {
        let e = conv.epoch(&d, &mut rng).expect("epoch");
        first.get_or_insert(e.held_out);
        if e.done {
            assert!(e.held_out < 0.8 * first.expect("a first epoch"), "{e:?}");
            break;
        }
    }
    let weights = conv.finish().expect("weights");
    let mut classifier = ConvClassifier::new(&weights, 1.0).expect("engine");
    let chance = 1.0 / CLASSES as f64;
    let conv_test = Score::of(
        &predict_conv(&mut classifier, &d, test_runs).expect("predict"),
        &truth(&d, test_runs),
    );
    assert!(conv_test.accuracy > 2.0 * chance, "ConvNet {conv_test:?}");

    let feats = features(&mut classifier, &d).expect("features");
    let inputs = Inputs {
        values: &feats,
        dim: net.features,
    };
    let mut seq = SeqTraining::new(&d, inputs, &net, &p, &mut rng).expect("lstm");
    while !seq.epoch(&d, inputs, &mut rng).expect("epoch").done {}
    let lstm = seq.finish().expect("lstm weights");
    let mut engine = SeqClassifier::new(&net.lstm(net.features), &lstm).expect("engine");
    let predicted = predict_seq(&mut engine, inputs, test_runs).expect("predict");
    let both = Score::of(&predicted, &truth(&d, test_runs));
    assert!(both.accuracy > 2.0 * chance, "ConvNet + LSTM {both:?}");

    // The policy file holds both networks; the policy decides what the two engines did.
    let mut tensors = weights.tensors.clone();
    with_prefix(&mut tensors, "seq", lstm);
    let spec = PolicySpec {
        beams: BEAMS,
        net: net.clone(),
    };
    let file = Weights {
        spec: spec.clone(),
        tensors,
        version: 3,
    }
    .to_safetensors()
    .expect("file");
    let mut policy = SteeringPolicy::from_file(&file, BEAMS, &net, 1.0).expect("policy");
    let run = test_runs[0].clone();
    let decided: Vec<usize> = run
        .clone()
        .map(|i| policy.decide(d.scan(i)).expect("decide"))
        .collect();
    assert_eq!(decided, predicted[..run.len()]);
    // A bad scan is refused and leaves the state alone: the next decision is unchanged.
    let mut twin = SteeringPolicy::from_file(&file, BEAMS, &net, 1.0).expect("policy");
    let (a, b) = (d.scan(run.start), d.scan(run.start + 1));
    twin.decide(a).expect("first");
    assert!(twin.decide(&a[..10]).is_err());
    let mut nan = a.to_vec();
    nan[3] = f32::NAN;
    assert!(matches!(
        twin.decide(&nan),
        Err(ScanError::Range { beam: 3, .. })
    ));
    policy.reset();
    policy.decide(a).expect("first");
    assert_eq!(twin.decide(b), policy.decide(b));
    // A file for other sizes is refused.
    let other = NetParams {
        hidden: 8,
        ..net.clone()
    };
    assert!(SteeringPolicy::from_file(&file, BEAMS, &other, 1.0).is_err());
    assert!(SteeringPolicy::from_file(&file[..file.len() / 2], BEAMS, &net, 1.0).is_err());
}

#[test]
fn training_in_chunks_is_training_in_whole_epochs() {
    let (scans, classes, runs) = drives(3, 80, 4);
    let d = Drives {
        scans: &scans,
        beams: BEAMS,
        classes: &classes,
        runs: &runs,
    };
    let p = TrainParams {
        epochs: 2,
        seq_epochs: 2,
        batch: 16,
        streams: 2,
        stream: 30,
        window: 8,
        ..TrainParams::default()
    };
    let net = small_net();
    let (mut r1, mut r2) = (seeded(7), seeded(7));
    let mut whole = ConvTraining::new(&d, &net, &p, &mut r1).expect("conv");
    let mut chunked = ConvTraining::new(&d, &net, &p, &mut r2).expect("conv");
    for _ in 0..2 {
        let a = whole.epoch(&d, &mut r1).expect("epoch");
        let b = loop {
            if let Some(e) = chunked.advance(&d, &mut r2, 3).expect("chunk") {
                break e;
            }
        };
        assert_eq!(a, b);
    }
    let weights = whole.finish().expect("weights");
    assert_eq!(weights, chunked.finish().expect("weights"));
    let mut c = ConvClassifier::new(&weights, 1.0).expect("engine");
    let feats = features(&mut c, &d).expect("features");
    let inputs = Inputs {
        values: &feats,
        dim: net.features,
    };
    let mut whole = SeqTraining::new(&d, inputs, &net, &p, &mut r1).expect("lstm");
    let mut chunked = SeqTraining::new(&d, inputs, &net, &p, &mut r2).expect("lstm");
    for _ in 0..2 {
        let a = whole.epoch(&d, inputs, &mut r1).expect("epoch");
        let b = loop {
            if let Some(e) = chunked.advance(&d, inputs, &mut r2, 1).expect("chunk") {
                break e;
            }
        };
        assert_eq!(a, b);
    }
    assert_eq!(whole.finish().expect("w"), chunked.finish().expect("w"));
}
