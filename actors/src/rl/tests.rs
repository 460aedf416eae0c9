//! The learner as a whole: TRPO learns the point task inside its trust region, repeats with
//! its seed, and refuses what does not fit.

use std::ops::ControlFlow;

use rand::SeedableRng;

use super::*;

/// Eight copies of the point task with 50-step episodes.
fn point() -> PointTarget {
    PointTarget::new(8, 50)
}

/// `updates` updates from `seed`, every update's stats.
fn run(config: TrpoConfig, seed: u64, updates: usize) -> (Trpo, Vec<UpdateStats>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut trpo = Trpo::new(config, 4, 2, &mut rng).expect("trpo");
    let mut env = point();
    let mut seen = Vec::new();
    let batch = trpo.config().timesteps_per_batch;
    let done = trpo
        .learn(&mut env, batch * updates, &mut rng, |s| {
            seen.push(s.clone());
            ControlFlow::Continue(())
        })
        .expect("learn");
    assert_eq!(done, updates);
    (trpo, seen)
}

fn mean_return(stats: &[UpdateStats]) -> f64 {
    let r: Vec<f64> = stats.iter().filter_map(|s| s.mean_episode_return).collect();
    r.iter().sum::<f64>() / r.len() as f64
}

#[test]
fn trpo_learns_the_point_task_within_the_trust_region() {
    let config = TrpoConfig::default();
    let max_kl = config.max_kl;
    let t = std::time::Instant::now();
    let (_, stats) = run(config, 1, 40);
    let (first, last) = (mean_return(&stats[..5]), mean_return(&stats[35..]));
    eprintln!(
        "returns: first {first:.2}, last {last:.2}, {:?}",
        t.elapsed()
    );
    for s in &stats {
        eprintln!(
            "{:3} ret {:7.2} kl {:.5} ls {} ent {:.3} vloss {:.3} ev {:.3}",
            s.update,
            s.mean_episode_return.unwrap_or(f64::NAN),
            s.mean_kl,
            s.line_search_steps,
            s.entropy,
            s.value_loss,
            s.explained_variance
        );
        assert!(
            s.mean_kl <= 1.5 * max_kl,
            "update {}: KL {}",
            s.update,
            s.mean_kl
        );
        if s.accepted {
            assert!(s.mean_kl > 0.0 && s.surrogate_improvement >= 0.0);
        }
    }
    assert!(
        stats.iter().filter(|s| s.accepted).count() >= 30,
        "most steps are taken"
    );
    assert!(last > first + 10.0, "first {first}, last {last}");
}

#[test]
fn the_same_seed_gives_the_same_bits_and_another_seed_does_not() {
    let config = || TrpoConfig {
        timesteps_per_batch: 256,
        ..TrpoConfig::default()
    };
    let bits = |stats: &[UpdateStats]| format!("{stats:?}");
    let (a, stats_a) = run(config(), 7, 3);
    let (b, stats_b) = run(config(), 7, 3);
    let (c, stats_c) = run(config(), 8, 3);
    assert_eq!(bits(&stats_a), bits(&stats_b));
    assert_eq!(a.policy().flat().expect("a"), b.policy().flat().expect("b"));
    assert_eq!(a.value_params(), b.value_params());
    assert_ne!(bits(&stats_a), bits(&stats_c));
    assert_ne!(a.policy().flat().expect("a"), c.policy().flat().expect("c"));
    assert!(stats_a.iter().all(|s| s.accepted), "{stats_a:?}");
}

#[test]
fn mismatched_environments_rollouts_and_settings_are_refused() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let bad = TrpoConfig {
        max_kl: 0.0,
        ..TrpoConfig::default()
    };
    assert!(matches!(
        Trpo::new(bad, 4, 2, &mut rng),
        Err(RlError::Config(e)) if e.field == "trpo.max_kl"
    ));
    let mut trpo = Trpo::new(TrpoConfig::default(), 4, 2, &mut rng).expect("trpo");
    let never = |_: &UpdateStats| -> ControlFlow<()> { panic!("no update may run") };
    // Three copies do not divide 1024 steps; a 3-value action is not the policy's.
    let three = trpo.learn(&mut PointTarget::new(3, 50), 1024, &mut rng, never);
    assert!(matches!(
        three,
        Err(RlError::Mismatch {
            env: 3,
            learner: 1024,
            ..
        })
    ));
    let mut other = Trpo::new(TrpoConfig::default(), 4, 3, &mut rng).expect("trpo");
    let wrong = other.learn(&mut point(), 1024, &mut rng, never);
    assert!(matches!(
        wrong,
        Err(RlError::Mismatch {
            env: 2,
            learner: 3,
            ..
        })
    ));
    // A rollout with a missing transition is refused before anything changes.
    let theta = trpo.policy().flat().expect("flat");
    let mut env = point();
    let mut collector = RolloutCollector::new(&env, 16);
    let mut sampler = trpo.policy().sampler().expect("sampler");
    let mut rollout = collector
        .collect(&mut sampler, &mut env, &mut rng)
        .expect("collect")
        .clone();
    assert_eq!(rollout.len(), 128);
    rollout.rewards.pop();
    assert!(matches!(
        trpo.update(&rollout, &mut rng),
        Err(RlError::Length {
            what: "rollout rewards",
            expected: 128,
            got: 127
        })
    ));
    assert_eq!(trpo.policy().flat().expect("flat"), theta);
    assert_eq!(trpo.timesteps(), 0);
}

#[test]
fn learning_stops_when_the_caller_says_so_and_the_collector_counts_episodes() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let config = TrpoConfig {
        timesteps_per_batch: 128,
        vf_batch_size: 64,
        ..TrpoConfig::default()
    };
    let mut trpo = Trpo::new(config, 4, 2, &mut rng).expect("trpo");
    let mut calls = 0;
    let updates = trpo
        .learn(&mut PointTarget::new(4, 10), 128 * 50, &mut rng, |s| {
            calls += 1;
            // 4 copies × 32 steps with 10-step episodes: 3 endings per copy per batch.
            assert_eq!(s.episodes, 12);
            assert_eq!(s.mean_episode_length, Some(10.0));
            if s.update == 2 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .expect("learn");
    assert_eq!((updates, calls, trpo.timesteps()), (2, 2, 256));
}
