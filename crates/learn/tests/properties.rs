//! Property tests: the CSV reader never panics on any input, and EM on any finite data returns
//! finite parameters with positive-definite covariances.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use reprise_learn::{fit, Demonstration, FitOptions};

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_the_csv_reader(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = Demonstration::from_csv_bytes("fuzz.csv", &bytes);
    }

    #[test]
    fn arbitrary_numeric_tables_never_panic_the_csv_reader(
        rows in proptest::collection::vec(proptest::collection::vec(
            prop_oneof![any::<f64>(), -1e3f64..1e3, Just(f64::NAN), Just(f64::INFINITY)], 0..5), 0..40),
        header in proptest::collection::vec("[a-z]{0,3}", 0..5),
    ) {
        let mut s = String::from("t");
        for h in &header {
            s.push(',');
            s.push_str(h);
        }
        s.push('\n');
        for r in &rows {
            let line: Vec<String> = r.iter().map(|v| v.to_string()).collect();
            s.push_str(&line.join(","));
            s.push('\n');
        }
        match Demonstration::from_csv_bytes("t.csv", s.as_bytes()) {
            Ok(d) => {
                prop_assert!(d.len() >= reprise_learn::demo::MIN_ROWS);
                prop_assert!(d.t_s.windows(2).all(|w| w[1] > w[0]));
                prop_assert!(d.columns.iter().flatten().all(|v| v.is_finite()));
            }
            Err(e) => prop_assert!(e.to_string().starts_with("t.csv")),
        }
    }

    #[test]
    fn em_on_arbitrary_finite_data_is_finite_and_positive_definite(
        data in proptest::collection::vec(prop_oneof![-1e4f64..1e4, Just(0.0), Just(1.0)], 1..120),
        d in 1usize..4,
        k in 1usize..6,
        circular in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let n = data.len() / d;
        prop_assume!(n >= 1);
        let data = &data[..n * d];
        let mut circ = vec![false; d];
        circ[d - 1] = circular;
        let (g, rep) = fit(data, d, &circ, k, &FitOptions { seed, max_iterations: 30, ..FitOptions::default() }).unwrap();
        prop_assert!(rep.log_likelihood.is_finite());
        g.validate().unwrap();
        prop_assert!(g.weights().iter().all(|w| w.is_finite()));
        for c in 0..g.k() {
            prop_assert!(g.mean(c).iter().all(|v| v.is_finite()));
        }
    }
}
