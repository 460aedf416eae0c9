//! Generalised advantage estimation, GAE(λ) (Schulman et al. 2016), over a batch of
//! `steps × envs` transitions stored step-major (index `t · envs + e`).
//!
//! As SB2's `add_vtarg_and_adv`: `δₜ = rₜ + γ V(sₜ₊₁)(1 − doneₜ) − V(sₜ)`,
//! `Âₜ = δₜ + γλ(1 − doneₜ) Âₜ₊₁`, where `doneₜ` says step t ended its episode (its next
//! observation is already the reset one, so neither its value nor the advantages after it
//! belong to this episode). After the batch's last step the bootstrap value is that of the
//! observation after the batch (`last_values`). The value targets are `Â + V`.

use super::RlError;

/// Writes GAE(λ) advantages and value targets for `rewards`, `values`, `dones` (each
/// `steps × envs`, step-major) and the values of the observations after the batch
/// (`last_values`, one per environment) into `advantages` and `returns`.
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    gamma: f64,
    lambda: f64,
    advantages: &mut [f64],
    returns: &mut [f64],
) -> Result<(), RlError> {
    let envs = last_values.len();
    let n = rewards.len();
    for (what, got) in [
        ("values", values.len()),
        ("dones", dones.len()),
        ("advantages", advantages.len()),
        ("returns", returns.len()),
    ] {
        if got != n {
            return Err(RlError::Length {
                what,
                expected: n,
                got,
            });
        }
    }
    if envs == 0 || !n.is_multiple_of(envs) {
        return Err(RlError::Length {
            what: "transitions (whole steps of every environment)",
            expected: n.div_ceil(envs.max(1)) * envs.max(1),
            got: n,
        });
    }
    for (e, last) in last_values.iter().enumerate() {
        let mut next_value = f64::from(*last);
        let mut next_advantage = 0.0;
        for i in (e..n).step_by(envs).rev() {
            let live = if dones[i] { 0.0 } else { 1.0 };
            let value = f64::from(values[i]);
            let delta = f64::from(rewards[i]) + gamma * next_value * live - value;
            next_advantage = delta + gamma * lambda * live * next_advantage;
            advantages[i] = next_advantage;
            returns[i] = next_advantage + value;
            next_value = value;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_hand_computed_batch_with_an_episode_end() {
        // Two environments, three steps, step-major; env 0's episode ends at step 1.
        let rewards = [1.0, 0.0, 2.0, 0.0, 3.0, 1.0];
        let values = [0.5, 0.0, 1.0, 0.0, 1.5, 0.0];
        let dones = [false, false, true, false, false, false];
        let last = [2.0, 4.0];
        let (mut adv, mut ret) = ([0.0; 6], [0.0; 6]);
        gae(
            &rewards, &values, &dones, &last, 0.5, 0.5, &mut adv, &mut ret,
        )
        .expect("gae");
        // env 0: δ₂ = 3 + ½·2 − 1.5 = 2.5; δ₁ = 2 − 1 = 1 (done: no bootstrap, no carry);
        //        δ₀ = 1 + ½·1 − ½ = 1, Â₀ = 1 + ¼·1 = 1.25.
        // env 1: δ₂ = 1 + ½·4 = 3; Â₁ = ¼·3 = 0.75; Â₀ = ¼·0.75 = 0.1875.
        let want_adv = [1.25, 0.1875, 1.0, 0.75, 2.5, 3.0];
        for (k, (a, w)) in adv.iter().zip(want_adv).enumerate() {
            assert!((a - w).abs() < 1e-12, "advantage {k}: {a} vs {w}");
            assert!(
                (ret[k] - (w + f64::from(values[k]))).abs() < 1e-12,
                "return {k}"
            );
        }
    }

    #[test]
    fn lambda_one_gives_discounted_returns_and_sizes_are_checked() {
        let rewards = [1.0, 1.0, 1.0];
        let (mut adv, mut ret) = ([0.0; 3], [0.0; 3]);
        let values = [0.3, -0.2, 0.7];
        gae(
            &rewards,
            &values,
            &[false; 3],
            &[10.0],
            0.9,
            1.0,
            &mut adv,
            &mut ret,
        )
        .expect("gae");
        // Monte-Carlo return with the bootstrap: 1 + 0.9 + 0.81 + 0.729·10.
        assert!(
            (ret[0] - (1.0 + 0.9 + 0.81 + 7.29)).abs() < 1e-9,
            "{}",
            ret[0]
        );
        let short = gae(
            &rewards,
            &values[..2],
            &[false; 3],
            &[0.0],
            0.9,
            1.0,
            &mut adv,
            &mut ret,
        );
        assert!(matches!(short, Err(RlError::Length { what: "values", .. })));
        let ragged = gae(
            &rewards,
            &values,
            &[false; 3],
            &[0.0; 2],
            0.9,
            1.0,
            &mut adv,
            &mut ret,
        );
        assert!(matches!(ragged, Err(RlError::Length { .. })));
    }
}
