//! The candle training glue every trainer shares: trainable tensors by name ([`VarStore`]),
//! PyTorch's initialisation ([`uniform`]), shuffling ([`shuffle`], [`Batches`]), Adam with its
//! weight decay stated ([`adam`]), a step with gradient clipping ([`step`]), the held-out
//! best iterate with early stopping ([`EarlyStopping`]), and the learning rate cut when the
//! held-out loss stalls ([`Plateau`], Keras's `ReduceLROnPlateau`).
//!
//! Everything that draws takes the caller's random number generator and draws in a fixed
//! order, so a seeded run trains the same weights every time (the deterministic mode's trace
//! digests include the weights a trainer publishes).
//!
//! The trainable networks themselves live beside their inference engines
//! ([`super::mlp::MlpNet`], [`super::gru::GruNet`], [`super::lstm::LstmNet`],
//! [`super::conv::ConvNet`]), and write the tensors those engines read.

use std::collections::HashMap;

use candle_core::{Device, Tensor, Var};
use candle_nn::Optimizer;
use rand::RngExt;

/// `n` values uniform in `±bound`, as PyTorch initialises linear and recurrent layers
/// (`bound = 1/√fan_in`, or `1/√hidden` for recurrent ones).
pub fn uniform(n: usize, bound: f64, rng: &mut impl rand::Rng) -> Vec<f32> {
    (0..n)
        .map(|_| ((2.0 * rng.random::<f64>() - 1.0) * bound) as f32)
        .collect()
}

/// Shuffles `order` in place (Fisher–Yates, from the last element down).
pub fn shuffle(order: &mut [usize], rng: &mut impl rand::Rng) {
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
}

/// A network trained in candle: its variables live in a [`VarStore`], and what it writes are
/// the tensors its engine reads.
pub trait Trainable {
    /// Its trainable tensors.
    fn store(&self) -> &VarStore;

    /// The trainable variables, for the optimiser.
    fn vars(&self) -> Vec<Var> {
        self.store().vars()
    }

    /// The weights as named arrays (row-major).
    fn tensors(&self) -> candle_core::Result<HashMap<String, Vec<f32>>> {
        self.store().snapshot()
    }

    /// Overwrites the weights `tensors` names (to restore the best iterate).
    fn set_tensors(&self, tensors: &HashMap<String, Vec<f32>>) -> candle_core::Result<()> {
        self.store().restore(tensors)
    }
}

/// Trainable tensors by name (PyTorch's names), in the order they were added.
#[derive(Default)]
pub struct VarStore {
    vars: Vec<(String, Var)>,
}

impl VarStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `name` of `shape`, [`uniform`] in `±bound`, and returns it.
    pub fn add_uniform(
        &mut self,
        name: &str,
        shape: &[usize],
        bound: f64,
        rng: &mut impl rand::Rng,
    ) -> candle_core::Result<Var> {
        let n: usize = shape.iter().product();
        let t = Tensor::from_vec(uniform(n, bound, rng), shape, &Device::Cpu)?;
        let var = Var::from_tensor(&t)?;
        self.vars.push((name.to_owned(), var.clone()));
        Ok(var)
    }

    /// The tensor `name`.
    pub fn get(&self, name: &str) -> candle_core::Result<&Tensor> {
        self.vars
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_tensor())
            .ok_or_else(|| candle_core::Error::CannotFindTensor { path: name.into() })
    }

    /// Every variable, for the optimiser.
    pub fn vars(&self) -> Vec<Var> {
        self.vars.iter().map(|(_, v)| v.clone()).collect()
    }

    /// The current values, by name (row-major).
    pub fn snapshot(&self) -> candle_core::Result<HashMap<String, Vec<f32>>> {
        self.vars
            .iter()
            .map(|(n, v)| Ok((n.clone(), v.as_tensor().flatten_all()?.to_vec1::<f32>()?)))
            .collect()
    }

    /// Overwrites every variable that `values` names (to restore the best iterate); others
    /// stay. A value of the wrong length is an error.
    pub fn restore(&self, values: &HashMap<String, Vec<f32>>) -> candle_core::Result<()> {
        for (name, var) in &self.vars {
            if let Some(v) = values.get(name) {
                var.set(&Tensor::from_vec(v.clone(), var.shape(), &Device::Cpu)?)?;
            }
        }
        Ok(())
    }
}

/// Adam with decoupled weight decay `weight_decay` (0: plain Adam) — stated, because candle's
/// `AdamW` defaults to 0.01, which no paper here uses.
pub fn adam(vars: Vec<Var>, lr: f64, weight_decay: f64) -> candle_core::Result<candle_nn::AdamW> {
    candle_nn::AdamW::new(
        vars,
        candle_nn::ParamsAdamW {
            lr,
            weight_decay,
            ..Default::default()
        },
    )
}

/// One optimiser step on `loss`, its gradient scaled down to global norm `clip` if larger
/// (`clip` 0: as it is).
pub fn step(
    opt: &mut candle_nn::AdamW,
    vars: &[Var],
    loss: &Tensor,
    clip: f64,
) -> candle_core::Result<()> {
    let mut grads = loss.backward()?;
    if clip > 0.0 {
        let mut sq = 0.0;
        for v in vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                sq += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
            }
        }
        let norm = sq.sqrt();
        if norm > clip {
            for v in vars {
                if let Some(g) = grads.remove(v.as_tensor()) {
                    grads.insert(v.as_tensor(), (g * (clip / norm))?);
                }
            }
        }
    }
    opt.step(&grads)
}

/// Mini-batches drawn without replacement from a set of sample indices, reshuffled each time
/// the set runs out; the samples left over at the end of a pass wait for the next shuffle.
pub struct Batches {
    order: Vec<usize>,
    cursor: usize,
    batch: usize,
}

impl Batches {
    /// Batches of `batch` (at most `samples.len()`) of `samples`; the first call shuffles.
    pub fn new(samples: Vec<usize>, batch: usize) -> Self {
        let batch = batch.clamp(1, samples.len().max(1));
        Self {
            cursor: samples.len(),
            order: samples,
            batch,
        }
    }

    /// The next batch.
    pub fn next(&mut self, rng: &mut impl rand::Rng) -> &[usize] {
        if self.cursor + self.batch > self.order.len() {
            shuffle(&mut self.order, rng);
            self.cursor = 0;
        }
        let b = &self.order[self.cursor..(self.cursor + self.batch).min(self.order.len())];
        self.cursor += self.batch;
        b
    }
}

/// What [`EarlyStopping::observe`] concluded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// A new best held-out loss: its snapshot was kept.
    Improved,
    /// No improvement, patience left.
    Continue,
    /// No improvement for `patience` measurements: stop.
    Stop,
}

/// The best held-out loss so far, the iteration (epoch, step) it was reached at and a snapshot
/// of the weights then; with a patience, when to stop.
pub struct EarlyStopping<T> {
    /// The best loss and where it was measured (`+∞`, 0 before the first).
    pub best: (f64, usize),
    /// The weights at the best measurement.
    pub snapshot: Option<T>,
    patience: Option<usize>,
    since_best: usize,
}

impl<T> EarlyStopping<T> {
    /// Keeps the best of every measurement; stops after `patience` measurements without
    /// improvement (`None`: never).
    pub fn new(patience: Option<usize>) -> Self {
        Self {
            best: (f64::INFINITY, 0),
            snapshot: None,
            patience,
            since_best: 0,
        }
    }

    /// Starts from `snapshot` (restored if no measurement ever improves on `+∞`).
    pub fn starting_from(mut self, snapshot: T) -> Self {
        self.snapshot = Some(snapshot);
        self
    }

    /// Records the held-out `loss` at iteration `at`; `snapshot` is called only for a new best.
    pub fn observe<E>(
        &mut self,
        loss: f64,
        at: usize,
        snapshot: impl FnOnce() -> Result<T, E>,
    ) -> Result<Progress, E> {
        if loss < self.best.0 {
            self.best = (loss, at);
            self.snapshot = Some(snapshot()?);
            self.since_best = 0;
            return Ok(Progress::Improved);
        }
        self.since_best += 1;
        Ok(match self.patience {
            Some(p) if self.since_best >= p => Progress::Stop,
            _ => Progress::Continue,
        })
    }
}

/// Keras's `ReduceLROnPlateau`: after `patience` measurements without a new best held-out
/// loss, the learning rate is multiplied by `factor` (not below `min_lr`) and the count starts
/// again. Keras counts an improvement only below the best by its `min_delta` (1e-4); here any
/// strictly lower loss counts, as in [`EarlyStopping`], so the two agree on what a stall is.
#[derive(Clone, Debug, PartialEq)]
pub struct Plateau {
    factor: f64,
    patience: usize,
    min_lr: f64,
    best: f64,
    since_best: usize,
}

impl Plateau {
    /// Cuts by `factor` (in (0, 1)) after `patience` stalled measurements, down to `min_lr`.
    pub fn new(factor: f64, patience: usize, min_lr: f64) -> Self {
        Self {
            factor,
            patience: patience.max(1),
            min_lr,
            best: f64::INFINITY,
            since_best: 0,
        }
    }

    /// Records the held-out `loss`; returns the new learning rate when it is time to cut the
    /// current `lr`.
    pub fn observe(&mut self, loss: f64, lr: f64) -> Option<f64> {
        if loss < self.best {
            self.best = loss;
            self.since_best = 0;
            return None;
        }
        self.since_best += 1;
        if self.since_best < self.patience || lr <= self.min_lr {
            return None;
        }
        self.since_best = 0;
        Some((lr * self.factor).max(self.min_lr))
    }
}

/// The loss before and after `steps` Adam steps at `lr` on `loss` (the layers' tests: a
/// network fits a small task through its candle form).
#[cfg(test)]
pub(crate) fn fit_briefly(
    vars: Vec<Var>,
    lr: f64,
    steps: usize,
    loss: impl Fn() -> Tensor,
) -> (f32, f32) {
    let value = |t: Tensor| t.to_scalar::<f32>().expect("loss");
    let before = value(loss());
    let mut opt = adam(vars.clone(), lr, 0.0).expect("adam");
    for _ in 0..steps {
        step(&mut opt, &vars, &loss(), 0.0).expect("step");
    }
    (before, value(loss()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn early_stopping_keeps_the_best_and_stops_after_the_patience() {
        let mut es = EarlyStopping::new(Some(2)).starting_from(0);
        let mut seen = Vec::new();
        for (at, loss) in [3.0, 2.0, 2.5, 1.0, 1.5, 1.2, 0.5].into_iter().enumerate() {
            let p = es.observe(loss, at, || Ok::<_, ()>(at)).expect("observe");
            seen.push(p);
            if p == Progress::Stop {
                break;
            }
        }
        use Progress::*;
        assert_eq!(
            seen,
            [Improved, Improved, Continue, Improved, Continue, Stop]
        );
        assert_eq!((es.best, es.snapshot), ((1.0, 3), Some(3)));
        let mut never = EarlyStopping::<u8>::new(None);
        for at in 0..100 {
            assert_ne!(never.observe(1.0, at, || Ok::<_, ()>(0)), Ok(Stop));
        }
    }

    #[test]
    fn plateau_cuts_the_rate_after_its_patience_and_not_below_the_floor() {
        let mut p = Plateau::new(0.3, 2, 0.05);
        let mut lr = 1.0;
        let mut cuts = Vec::new();
        for (k, loss) in [5.0, 4.0, 4.5, 4.2, 3.0, 3.1, 3.2, 3.3, 3.4, 3.5, 3.6]
            .into_iter()
            .enumerate()
        {
            if let Some(next) = p.observe(loss, lr) {
                lr = next;
                cuts.push((k, lr));
            }
        }
        // Stalls at 2–3 (cut), 5–6 (cut), 7–8 (cut, to the floor), 9–10 (at the floor: none).
        assert_eq!(cuts.len(), 3, "{cuts:?}");
        assert_eq!(cuts[0].0, 3);
        assert!((cuts[0].1 - 0.3).abs() < 1e-12);
        assert!((cuts[1].1 - 0.09).abs() < 1e-12);
        assert_eq!(cuts[2], (8, 0.05));
    }

    #[test]
    fn batches_cover_every_sample_once_per_pass_and_repeat_with_the_seed() {
        let draw = |seed| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut b = Batches::new((0..10).collect(), 3);
            (0..6)
                .map(|_| b.next(&mut rng).to_vec())
                .collect::<Vec<_>>()
        };
        let batches = draw(1);
        assert_eq!(draw(1), batches);
        assert_ne!(draw(2), batches);
        // Three batches of three per pass of ten; no sample twice within a pass.
        for pass in batches.chunks(3) {
            let mut seen: Vec<usize> = pass.iter().flatten().copied().collect();
            seen.sort_unstable();
            seen.dedup();
            assert_eq!(seen.len(), 9);
        }
    }

    #[test]
    fn clipping_bounds_the_gradient_and_restore_undoes_a_step() {
        let moved = |clip: f64| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let mut store = VarStore::new();
            let w = store.add_uniform("w", &[4], 1.0, &mut rng).expect("var");
            let before = store.snapshot().expect("snapshot");
            assert!(before["w"].iter().all(|v| v.abs() <= 1.0));
            let mut opt = adam(store.vars(), 0.1, 0.0).expect("adam");
            // Gradient 1000 per entry, global norm 2000.
            let loss = (w.as_tensor().sum_all().expect("sum") * 1000.0).expect("loss");
            step(&mut opt, &store.vars(), &loss, clip).expect("step");
            let after = store.snapshot().expect("snapshot");
            store.restore(&before).expect("restore");
            assert_eq!(store.snapshot().expect("snapshot"), before);
            assert!(store.get("missing").is_err());
            (before["w"][0] - after["w"][0]) as f64
        };
        // Adam's first step is lr·g/(|g| + 1e-8): lr for a large gradient, much less for one
        // clipped far below 1e-8.
        assert!((moved(0.0) - 0.1).abs() < 1e-6);
        assert!(
            (moved(1e6) - 0.1).abs() < 1e-6,
            "a large bound changes nothing"
        );
        let clipped = moved(1e-10);
        assert!(clipped > 0.0 && clipped < 1e-3, "{clipped}");
    }
}
