//! Conjugate gradient: solves `A x = b` for a symmetric positive-definite `A` known only
//! through its products `A v`, as TRPO needs for the natural direction `F⁻¹ g` (the Fisher
//! matrix of a policy with thousands of parameters is never formed).
//!
//! The iteration is SB2's `cg` (`common/cg.py`): start from `x = 0`, stop after `iterations`
//! products or once `rᵀr` falls below `residual_tol`. One difference: the tolerance is also
//! checked before the first product, so `b = 0` gives `x = 0` where SB2 divides 0 by 0.

use nalgebra::DVector;

/// What [`conjugate_gradient`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct CgSolution {
    /// The approximate solution.
    pub x: DVector<f64>,
    /// Products `A v` taken.
    pub iterations: usize,
    /// `rᵀr` of the last residual.
    pub residual: f64,
}

/// Approximately solves `A x = b`, `A` given by `apply(v) = A v`, in at most `iterations`
/// products, stopping early once `rᵀr < residual_tol`.
pub fn conjugate_gradient<E>(
    mut apply: impl FnMut(&DVector<f64>) -> Result<DVector<f64>, E>,
    b: &DVector<f64>,
    iterations: usize,
    residual_tol: f64,
) -> Result<CgSolution, E> {
    let mut x = DVector::zeros(b.len());
    let mut r = b.clone();
    let mut p = b.clone();
    let mut rdotr = r.dot(&r);
    let mut taken = 0;
    while taken < iterations && rdotr >= residual_tol {
        let z = apply(&p)?;
        taken += 1;
        let alpha = rdotr / p.dot(&z);
        x.axpy(alpha, &p, 1.0);
        r.axpy(-alpha, &z, 1.0);
        let next = r.dot(&r);
        let mu = next / rdotr;
        p *= mu;
        p += &r;
        rdotr = next;
    }
    Ok(CgSolution {
        x,
        iterations: taken,
        residual: rdotr,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::{RngExt, SeedableRng};
    use std::convert::Infallible;

    #[test]
    fn solves_a_random_spd_system_like_a_direct_solve() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let n = 8;
        let m = DMatrix::from_fn(n, n, |_, _| rng.random::<f64>() - 0.5);
        let a = m.transpose() * &m + DMatrix::identity(n, n) * 0.5;
        let b = DVector::from_fn(n, |_, _| rng.random::<f64>() - 0.5);
        let want = a.clone().cholesky().expect("spd").solve(&b);
        let got = conjugate_gradient(|v| Ok::<_, Infallible>(&a * v), &b, 10, 1e-10).expect("cg");
        assert!((&got.x - &want).amax() < 1e-6, "{} vs {}", got.x, want);
        assert!(got.iterations <= 10 && got.residual < 1e-10);
        // Fewer iterations than dimensions leave a visible error on this system.
        let short = conjugate_gradient(|v| Ok::<_, Infallible>(&a * v), &b, 2, 1e-10).expect("cg");
        assert_eq!(short.iterations, 2);
        assert!((&short.x - &want).amax() > 1e-4);
    }

    #[test]
    fn stops_once_the_residual_is_small_and_passes_errors_on() {
        let b = DVector::from_vec(vec![1.0, -2.0, 3.0]);
        let got = conjugate_gradient(|v| Ok::<_, Infallible>(v * 2.0), &b, 10, 1e-10).expect("cg");
        assert_eq!(
            got.iterations, 1,
            "a multiple of I is solved in one product"
        );
        assert!((got.x - &b * 0.5).amax() < 1e-12);
        let failed = conjugate_gradient(|_| Err("no product"), &b, 10, 1e-10);
        assert_eq!(failed, Err("no product"));
    }
}
