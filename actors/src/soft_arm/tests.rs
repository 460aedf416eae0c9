//! The system's chain without actors: babbling on the plant, a forward model fitted to it, the
//! learned arm as an environment, TRPO in it.

use std::ops::ControlFlow;

use super::dataset::{Recording, babble};
use super::env::{LearnedArm, OBS_DIM, PayloadSpace};
use super::mocap::MocapParams;
use super::model::fit::{FitConfig, fit};
use super::model::{ForwardModel, ModelKind, ModelSpec};
use super::plant::{PlantParams, USED_KPA};
use super::seeded;
use crate::rl::{Trpo, TrpoConfig, VecEnv};

fn recordings(samples: usize) -> Vec<Recording> {
    let mut rng = seeded(11);
    [0.0, 115.0, 165.0]
        .into_iter()
        .map(|g| {
            babble(
                &PlantParams::default(),
                &MocapParams::default(),
                g,
                samples,
                0.1,
                &mut rng,
            )
            .expect("babbling")
        })
        .collect()
}

#[test]
fn babbling_stays_in_range_and_a_fitted_lstm_beats_persistence_on_the_plant() {
    let recs = recordings(1200);
    for rec in &recs {
        assert!(rec.samples.iter().all(|s| s.is_finite()));
        assert!(
            rec.samples
                .iter()
                .all(|s| s.tau_kpa.iter().all(|p| (0.0..=USED_KPA).contains(p)))
        );
        assert_eq!(
            rec.samples[0].tau_kpa, [0.0; 6],
            "babbling starts from rest"
        );
        // Steps of at most ±20 % of the range.
        for w in rec.samples.windows(2) {
            for (a, b) in w[0].tau_kpa.iter().zip(&w[1].tau_kpa) {
                assert!((a - b).abs() <= 0.2 * USED_KPA + 1e-9);
            }
        }
    }
    let mut spec = ModelSpec::paper(ModelKind::Lstm, 3);
    spec.hidden = Some(vec![32]);
    let config = FitConfig {
        max_epochs: 30,
        patience: 10,
        lr_patience: 5,
        learning_rate: 3e-3,
        ..FitConfig::default()
    };
    let (weights, report) = fit(&spec, &recs, &config, &mut seeded(12), 1, |_| {}).expect("fit");
    assert!(
        report.ee_mm.p50 < 0.7 * report.persistence_mm.p50,
        "LSTM {:?} vs persistence {:?}",
        report.ee_mm,
        report.persistence_mm
    );

    // The learned arm as an environment: TRPO's steps stay inside the trust region.
    let scaling = weights.scaling().expect("scaling");
    let spaces = recs.iter().map(PayloadSpace::of).collect();
    let mut env = LearnedArm::new(
        ForwardModel::new(&weights).expect("model"),
        scaling,
        spaces,
        4,
    )
    .expect("environment");
    assert_eq!(env.obs_dim(), OBS_DIM);
    let config = TrpoConfig {
        timesteps_per_batch: 256,
        ..TrpoConfig::default()
    };
    let max_kl = config.max_kl * config.kl_tolerance;
    let mut trpo = Trpo::new(config, OBS_DIM, 6, &mut seeded(13)).expect("trpo");
    let mut stats = Vec::new();
    trpo.learn(&mut env, 256 * 6, &mut seeded(14), |s| {
        stats.push(s.clone());
        ControlFlow::Continue(())
    })
    .expect("learn");
    assert_eq!(stats.len(), 6);
    assert!(stats.iter().any(|s| s.accepted));
    for s in stats.iter().filter(|s| s.accepted) {
        assert!(s.mean_kl <= max_kl, "KL {} over {max_kl}", s.mean_kl);
    }
    let ends = env.take_finished();
    assert!(!ends.is_empty(), "episodes end at their path's end");
    assert!(
        ends.iter()
            .all(|e| e.mean_error_m.is_finite() && e.steps > 5)
    );
}
