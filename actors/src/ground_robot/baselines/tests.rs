//! Each baseline on a small synthetic problem: five classes, each a random template in 20
//! dimensions plus Gaussian noise (templates at unit spread, noise 0.8, so a nearest-template
//! rule scores well above chance but not perfectly). Fits stay small: the suite runs in seconds
//! in the dev profile.

use super::*;
use crate::ground_robot::{gaussian, seeded};

const DIM: usize = 20;
const CLASSES: usize = 5;

struct Set {
    x: Vec<f32>,
    y: Vec<usize>,
}

impl Set {
    fn samples(&self) -> Samples<'_> {
        Samples {
            x: &self.x,
            dim: DIM,
            y: &self.y,
            classes: CLASSES,
        }
    }
}

/// `n` rows of the template problem; the templates come from `seed` 0 so train and test share
/// them, the rows from `seed`. Features are offset to 5, like LIDAR ranges in metres.
fn problem(n: usize, seed: u64) -> Set {
    let mut rng = seeded(0);
    let templates: Vec<f64> = (0..CLASSES * DIM).map(|_| gaussian(&mut rng)).collect();
    let mut rng = seeded(seed);
    let mut x = Vec::with_capacity(n * DIM);
    let mut y = Vec::with_capacity(n);
    for i in 0..n {
        let c = i % CLASSES;
        y.push(c);
        for j in 0..DIM {
            x.push((5.0 + templates[c * DIM + j] + 0.8 * gaussian(&mut rng)) as f32);
        }
    }
    Set { x, y }
}

fn accuracy(c: &Classifier, s: &Set) -> f64 {
    let pred = c.predict(&s.x, DIM).expect("prediction");
    assert_eq!(pred.len(), s.y.len());
    let right = pred.iter().zip(&s.y).filter(|(p, y)| p == y).count();
    right as f64 / s.y.len() as f64
}

/// Small caps and rounds so the whole suite stays fast; every method still sees enough rows.
fn quick_params() -> BaselineParams {
    let mut p = BaselineParams::default();
    p.svm.max_train = 300;
    p.gp.max_train = 250;
    p.adaboost.rounds = 20;
    p
}

#[test]
fn every_baseline_beats_chance_on_held_out_rows_and_fits_its_training_rows() {
    let train = problem(400, 1);
    let test = problem(300, 2);
    let params = quick_params();
    for method in Method::ALL {
        let c = fit(method, &params, &train.samples(), 7).expect("fit");
        assert_eq!(c.method(), method);
        let (train_acc, test_acc) = (accuracy(&c, &train), accuracy(&c, &test));
        // Chance is 0.2; a plain depth-limited tree is the weakest learner here.
        let floor = if method == Method::DecisionTree {
            0.45
        } else {
            0.6
        };
        assert!(
            test_acc > floor,
            "{}: held-out accuracy {test_acc:.3} not above {floor}",
            method.label()
        );
        assert!(
            train_acc + 0.02 >= test_acc,
            "{}: training accuracy {train_acc:.3} below held-out {test_acc:.3}",
            method.label()
        );
    }
}

#[test]
fn caps_bound_the_training_rows_and_keep_every_class() {
    let train = problem(400, 1);
    let params = quick_params();
    let svm = fit(Method::Svm, &params, &train.samples(), 3).expect("svm");
    assert_eq!(svm.trained_on(), 300);
    let gp = fit(Method::GaussianProcess, &params, &train.samples(), 3).expect("gp");
    assert_eq!(gp.trained_on(), 250);
    let knn = fit(Method::Knn, &params, &train.samples(), 3).expect("knn");
    assert_eq!(knn.trained_on(), 400);

    // A rare class (2 rows of 400) survives a cap of 40.
    let mut y = vec![0usize; 398];
    y.extend([1, 1]);
    let rows = stratified_subsample(&y, 2, 40, 5);
    assert_eq!(rows.len(), 40);
    assert!(rows.iter().any(|&r| y[r] == 1));
    assert!(
        rows.windows(2).all(|w| w[0] < w[1]),
        "indices ascending, distinct"
    );
    assert_ne!(
        rows,
        stratified_subsample(&y, 2, 40, 6),
        "the seed picks the rows"
    );
}

#[test]
fn the_same_seed_gives_the_same_predictions() {
    let train = problem(300, 3);
    let test = problem(200, 4);
    let params = quick_params();
    for method in Method::ALL {
        let a = fit(method, &params, &train.samples(), 11).expect("fit");
        let expected = a.predict(&test.x, DIM).expect("a");
        // Refit several times: the patched linfa-trees (vendor/linfa-trees) sums class
        // frequencies in a fixed order, so even exact split ties resolve the same way and
        // every method agrees exactly (unpatched, AdaBoost differed on up to 6 of 200 rows).
        for _ in 0..4 {
            let b = fit(method, &params, &train.samples(), 11).expect("refit");
            let b = b.predict(&test.x, DIM).expect("b");
            assert_eq!(expected, b, "{}", method.label());
        }
    }
}

#[test]
fn the_seed_changes_the_subsample() {
    let train = problem(400, 3);
    let mut params = quick_params();
    params.svm.max_train = 25;
    let test = problem(200, 4);
    let a = fit(Method::Svm, &params, &train.samples(), 1).expect("a");
    let b = fit(Method::Svm, &params, &train.samples(), 2).expect("b");
    assert_ne!(
        a.predict(&test.x, DIM).expect("a"),
        b.predict(&test.x, DIM).expect("b")
    );
}

#[test]
fn knn_breaks_a_vote_tie_by_the_nearest_neighbour() {
    // Two rows of class 0 near 0, two of class 1 near 1; with k = 4 the vote ties 2–2.
    let x = [0.0f32, 0.1, 0.9, 1.0];
    let y = [0, 0, 1, 1];
    let s = Samples {
        x: &x,
        dim: 1,
        y: &y,
        classes: 2,
    };
    let mut p = BaselineParams::default();
    p.knn.k = 4;
    let c = fit(Method::Knn, &p, &s, 0).expect("fit");
    assert_eq!(c.predict(&[0.2, 0.8], 1).expect("predict"), vec![0, 1]);
}

fn fit_err(s: &Samples, p: &BaselineParams) -> BaselineError {
    fit(Method::Knn, p, s, 0).expect_err("bad input accepted")
}

#[test]
fn bad_training_input_is_refused_with_its_error() {
    let good = problem(20, 5);
    let p = BaselineParams::default();
    let base = good.samples();

    let mut x = good.x.clone();
    x[3 * DIM + 4] = f32::NAN;
    let e = fit_err(&Samples { x: &x, ..base }, &p);
    assert!(
        matches!(
            e,
            BaselineError::NonFinite {
                row: 3,
                feature: 4,
                ..
            }
        ),
        "{e:?}"
    );

    let mut y = good.y.clone();
    y[7] = CLASSES;
    let e = fit_err(&Samples { y: &y, ..base }, &p);
    assert!(
        matches!(
            e,
            BaselineError::Label {
                row: 7,
                label: CLASSES,
                ..
            }
        ),
        "{e:?}"
    );

    let e = fit_err(
        &Samples {
            x: &[],
            y: &[],
            ..base
        },
        &p,
    );
    assert!(matches!(e, BaselineError::Empty), "{e:?}");

    let e = fit_err(
        &Samples {
            x: &good.x[1..],
            ..base
        },
        &p,
    );
    assert!(matches!(e, BaselineError::Ragged { .. }), "{e:?}");

    let e = fit_err(
        &Samples {
            y: &good.y[1..],
            ..base
        },
        &p,
    );
    assert!(
        matches!(
            e,
            BaselineError::LabelCount {
                rows: 20,
                labels: 19
            }
        ),
        "{e:?}"
    );

    let e = fit_err(&Samples { dim: 0, ..base }, &p);
    assert!(matches!(e, BaselineError::ZeroDim), "{e:?}");

    let e = fit_err(&Samples { classes: 1, ..base }, &p);
    assert!(matches!(e, BaselineError::TooFewClasses(1)), "{e:?}");

    let same = vec![2usize; 20];
    for method in [Method::Svm, Method::AdaBoost, Method::GaussianProcess] {
        let e = fit(method, &p, &Samples { y: &same, ..base }, 0).expect_err("one class");
        assert!(matches!(e, BaselineError::OneClass(2)), "{e:?}");
    }
}

#[test]
fn bad_prediction_input_is_refused_with_its_error() {
    let train = problem(50, 6);
    let c = fit(Method::DecisionTree, &quick_params(), &train.samples(), 0).expect("fit");
    let e = c.predict(&train.x, DIM - 1).expect_err("wrong dim");
    assert!(matches!(e, BaselineError::WrongDim { expected: DIM, got } if got == DIM - 1));
    let e = c.predict(&train.x[..DIM + 1], DIM).expect_err("ragged");
    assert!(matches!(e, BaselineError::Ragged { .. }), "{e:?}");
    let mut x = train.x[..2 * DIM].to_vec();
    x[DIM] = f32::INFINITY;
    let e = c.predict(&x, DIM).expect_err("infinite");
    assert!(
        matches!(
            e,
            BaselineError::NonFinite {
                row: 1,
                feature: 0,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(c.predict(&[], DIM).expect("no rows").is_empty());
}

#[test]
fn bad_params_are_refused_naming_the_field() {
    type Spoil = fn(&mut BaselineParams);
    let cases: [(&str, Spoil); 9] = [
        ("knn.k", |p| p.knn.k = 0),
        ("svm.c", |p| p.svm.c = -1.0),
        ("svm.width", |p| p.svm.width = SvmWidth::Gamma(f64::NAN)),
        ("svm.max_train", |p| p.svm.max_train = 1),
        ("tree.max_depth", |p| p.tree.max_depth = 0),
        ("adaboost.rounds", |p| p.adaboost.rounds = 0),
        ("adaboost.learning_rate", |p| p.adaboost.learning_rate = 0.0),
        ("gp.nugget", |p| p.gp.nugget = 0.0),
        ("gp.theta", |p| p.gp.theta = GpTheta::Kpls(0)),
    ];
    let train = problem(20, 5);
    for (field, spoil) in cases {
        let mut p = BaselineParams::default();
        spoil(&mut p);
        let e = p.validate().expect_err(field);
        assert!(
            matches!(&e, BaselineError::Param { field: f, .. } if *f == field),
            "{e:?}"
        );
        assert!(e.to_string().contains(field), "{e}");
        // `fit` validates too, whichever method it fits.
        assert!(matches!(
            fit(Method::Knn, &p, &train.samples(), 0),
            Err(BaselineError::Param { .. })
        ));
    }
    BaselineParams::default()
        .validate()
        .expect("defaults are valid");
}

#[test]
fn params_parse_from_yaml_like_json_and_reject_unknown_fields() {
    let p: BaselineParams = serde_json::from_str(
        r#"{"knn": {"k": 3}, "svm": {"width": {"gamma": 0.5}}, "gp": {"theta": {"kpls": 2}}}"#,
    )
    .expect("parse");
    assert_eq!(p.knn.k, 3);
    assert!(matches!(p.svm.width, SvmWidth::Gamma(g) if g == 0.5));
    assert!(matches!(p.gp.theta, GpTheta::Kpls(2)));
    assert_eq!(p.tree.max_depth, TreeParams::default().max_depth);
    let e = serde_json::from_str::<BaselineParams>(r#"{"svm": {"C": 1}}"#).expect_err("unknown");
    assert!(e.to_string().contains("unknown field `C`"), "{e}");
    let m: Method = serde_json::from_str(r#""gaussian_process""#).expect("method");
    assert_eq!(m, Method::GaussianProcess);
    assert_eq!(Method::AdaBoost.label(), "AdaBoost");
}

/// A fitted classifier can be shared with, or moved to, the study's worker threads.
const _: fn() = || {
    fn shareable<T: Send + Sync>() {}
    shareable::<Classifier>();
};
