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
