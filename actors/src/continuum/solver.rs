//! Fixed-step ODE solvers: classical Runge–Kutta (RK4) and Adams–Bashforth–Moulton (ABM4).
//!
//! The ANODE integrates its learned vector field with one of these, both when it is trained
//! (on candle tensors, so that autograd differentiates through every step) and when the
//! controller evaluates it (batched `f32`, see [`super::anode`]). The solvers here are written
//! once over [`OdeVector`], a vector that can form `y + Σ cᵢ·vᵢ`; that one trait covers a plain
//! `Vec<f64>` (tests, reference) and a candle `Tensor` (training).
//!
//! ABM4 is the paper's "fixed-adams": a four-step Adams–Bashforth predictor, one evaluation of
//! the field at the predicted point, the three-step Adams–Moulton corrector, and one more
//! evaluation at the corrected point (PECE). The first three steps, which lack history, are
//! taken with RK4 so that the method keeps order 4 (a low-order ramp-up would cost one order).
//! Fixed steps, not adaptive tolerances: the model is evaluated thousands of times per control
//! step and must cost the same every time.

/// A vector an ODE solver can step: `self + Σ cᵢ·vᵢ`.
pub trait OdeVector: Sized {
    /// What can go wrong forming a combination.
    type Error;
    /// `self + Σ c·v` over `terms`.
    fn combine(&self, terms: &[(f64, &Self)]) -> Result<Self, Self::Error>;
}

impl OdeVector for Vec<f64> {
    type Error = std::convert::Infallible;
    fn combine(&self, terms: &[(f64, &Self)]) -> Result<Self, Self::Error> {
        let mut out = self.clone();
        for (c, v) in terms {
            for (o, x) in out.iter_mut().zip(v.iter()) {
                *o += c * x;
            }
        }
        Ok(out)
    }
}

impl OdeVector for candle_core::Tensor {
    type Error = candle_core::Error;
    fn combine(&self, terms: &[(f64, &Self)]) -> Result<Self, Self::Error> {
        let mut out = self.clone();
        for (c, v) in terms {
            out = (out + v.affine(*c, 0.0)?)?;
        }
        Ok(out)
    }
}

/// Which fixed-step method integrates the field.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Classical Runge–Kutta, 4 evaluations per step.
    Rk4,
    /// Adams–Bashforth–Moulton PECE of order 4 (RK4 start), 2 evaluations per step.
    Abm4,
}

impl Method {
    /// Evaluations of the field for a solve of `steps` steps.
    pub fn evaluations(self, steps: usize) -> usize {
        match self {
            Method::Rk4 => 4 * steps,
            // f(y0); 3 more per RK4 start step; 1 per ABM step (the prediction); 1 per step
            // but the last for the history.
            Method::Abm4 => {
                let start = steps.min(3);
                1 + 3 * start + (steps - start) + (steps - 1)
            }
        }
    }

    /// Short name for weights metadata.
    pub fn name(self) -> &'static str {
        match self {
            Method::Rk4 => "rk4",
            Method::Abm4 => "abm4",
        }
    }
}

/// One RK4 step from `(t, y)` with `k1 = f(t, y)` already known.
fn rk4_step<V: OdeVector>(
    f: &mut impl FnMut(f64, &V) -> Result<V, V::Error>,
    t: f64,
    y: &V,
    k1: &V,
    h: f64,
) -> Result<V, V::Error> {
    let k2 = f(t + 0.5 * h, &y.combine(&[(0.5 * h, k1)])?)?;
    let k3 = f(t + 0.5 * h, &y.combine(&[(0.5 * h, &k2)])?)?;
    let k4 = f(t + h, &y.combine(&[(h, &k3)])?)?;
    y.combine(&[
        (h / 6.0, k1),
        (h / 3.0, &k2),
        (h / 3.0, &k3),
        (h / 6.0, &k4),
    ])
}

/// Integrates `y' = f(t, y)` from `t0` to `t1` in `steps` equal steps with `method`.
pub fn solve<V: OdeVector>(
    method: Method,
    mut f: impl FnMut(f64, &V) -> Result<V, V::Error>,
    y0: V,
    t0: f64,
    t1: f64,
    steps: usize,
) -> Result<V, V::Error> {
    let steps = steps.max(1);
    let h = (t1 - t0) / steps as f64;
    let mut y = y0;
    match method {
        Method::Rk4 => {
            for n in 0..steps {
                let t = t0 + n as f64 * h;
                let k1 = f(t, &y)?;
                y = rk4_step(&mut f, t, &y, &k1, h)?;
            }
            Ok(y)
        }
        Method::Abm4 => {
            // history[0] is f at the newest point.
            let mut history: Vec<V> = Vec::with_capacity(4);
            history.push(f(t0, &y)?);
            for n in 0..steps {
                let t = t0 + n as f64 * h;
                if history.len() < 4 {
                    y = rk4_step(&mut f, t, &y, &history[0], h)?;
                } else {
                    let (f0, f1, f2, f3) = (&history[0], &history[1], &history[2], &history[3]);
                    let predicted = y.combine(&[
                        (55.0 * h / 24.0, f0),
                        (-59.0 * h / 24.0, f1),
                        (37.0 * h / 24.0, f2),
                        (-9.0 * h / 24.0, f3),
                    ])?;
                    let fp = f(t + h, &predicted)?;
                    y = y.combine(&[
                        (9.0 * h / 24.0, &fp),
                        (19.0 * h / 24.0, f0),
                        (-5.0 * h / 24.0, f1),
                        (h / 24.0, f2),
                    ])?;
                }
                if n + 1 < steps {
                    history.insert(0, f(t + h, &y)?);
                    history.truncate(4);
                }
            }
            Ok(y)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y' = [y1, −y0] (a rotation): y(t) = [sin t, cos t] from [0, 1].
    fn rotation(method: Method, steps: usize, t1: f64) -> f64 {
        let y = solve(
            method,
            |_, y: &Vec<f64>| Ok(vec![y[1], -y[0]]),
            vec![0.0, 1.0],
            0.0,
            t1,
            steps,
        )
        .unwrap_or_else(|e: std::convert::Infallible| match e {});
        ((y[0] - t1.sin()).powi(2) + (y[1] - t1.cos()).powi(2)).sqrt()
    }

    #[test]
    fn both_methods_converge_with_order_four() {
        for method in [Method::Rk4, Method::Abm4] {
            let coarse = rotation(method, 20, 2.0);
            let fine = rotation(method, 40, 2.0);
            let order = (coarse / fine).log2();
            assert!(
                (3.7..4.5).contains(&order),
                "{method:?}: observed order {order:.2} ({coarse:e} → {fine:e})"
            );
            assert!(fine < 1e-5, "{method:?}: error {fine:e}");
        }
    }

    #[test]
    fn evaluation_counts_match_the_solver() {
        for method in [Method::Rk4, Method::Abm4] {
            for steps in [1, 2, 3, 4, 8] {
                let mut calls = 0;
                let _ = solve(
                    method,
                    |_, y: &Vec<f64>| {
                        calls += 1;
                        Ok::<_, std::convert::Infallible>(y.clone())
                    },
                    vec![1.0],
                    0.0,
                    1.0,
                    steps,
                );
                assert_eq!(calls, method.evaluations(steps), "{method:?} × {steps}");
            }
        }
    }
}
