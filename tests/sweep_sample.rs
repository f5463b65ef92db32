//! A target run's sweep measured on a sample of rows: each candidate's
//! estimated error brackets the error every row gives and its estimated
//! size is the size of its whole file; and a search on a sample chooses a
//! file that meets its target, measured against the data, and is no larger
//! than the one a search measuring every row chooses.

mod common;

use sssfactor::model::{AnyModel, Representation};
use sssfactor::pipeline::CompressOptions;
use sssfactor::pipeline::sweep::{self, SampleRows, SweepOptions};
use sssfactor::pipeline::target::{self, Target, TargetOptions};
use sssfactor::synth::{Pattern, Synthetic};

fn dataset() -> Synthetic {
    Synthetic::new((48, 48), (9, 9), 3, Pattern::Veins(6.0))
}

fn sweep_of(rows: SampleRows, dir: &std::path::Path) -> sweep::Sweep {
    let opts = SweepOptions {
        terms: vec![1, 2, 3, 4, 6, 8],
        degrees: vec![0, 1, 2, 4],
        compress: CompressOptions::default(),
        exact: false,
        rows,
    };
    sweep::sweep(&dataset(), &opts, &common::hidden(), dir).unwrap()
}

#[test]
fn a_sample_s_estimates_bracket_every_row_s_errors_and_sizes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let every = sweep_of(SampleRows::Every, a.path());
    let sample = sweep_of(SampleRows::Stride(4), b.path());
    assert_eq!(sample.sample().len(), 48 * 48 / 4);
    assert!(every.sample().is_all() && !sample.sample().is_all());
    assert!(
        sample.model(0).is_err(),
        "a sample has no whole model to give"
    );
    let mut worst_rmse: f64 = 0.0;
    let mut sizes = Vec::new();
    for i in 0..every.len() {
        assert_eq!(every.params(i), sample.params(i));
        let exact = every.fit(i);
        let estimate = sample.fit(i);
        // the data's own sums come from every row
        assert_eq!(estimate.data_max, exact.data_max, "candidate {i}");
        let (lo, hi) = sample.rmse_within(i, 3.0);
        assert!(
            lo <= exact.rmse && exact.rmse <= hi,
            "candidate {:?}: RMSE {:.5e} of every row outside the sample's {lo:.5e}..{hi:.5e}",
            every.params(i),
            exact.rmse
        );
        let (l1, h1) = sample.rmse_within(i, 1.0);
        assert!(l1 < estimate.rmse && estimate.rmse < h1 && h1 - l1 < 0.2 * exact.rmse);
        worst_rmse = worst_rmse.max((estimate.rmse / exact.rmse - 1.0).abs());
        sizes.push((every.bytes(i).unwrap(), sample.bytes(i).unwrap()));
    }
    assert!(worst_rmse < 0.05, "an estimate {worst_rmse:.3} off");
    // sizes: within 10%, and in the same order wherever two files differ
    // by more than 10%
    let mut worst_bytes: f64 = 0.0;
    for (i, &(want, got)) in sizes.iter().enumerate() {
        worst_bytes = worst_bytes.max((got as f64 / want as f64 - 1.0).abs());
        for (j, &(w2, g2)) in sizes.iter().enumerate() {
            if w2 as f64 > want as f64 * 1.1 {
                assert!(
                    g2 > got,
                    "{:?} ({want} bytes) and {:?} ({w2}): {got} and {g2} estimated",
                    every.params(i),
                    every.params(j)
                );
            }
        }
    }
    eprintln!("sizes at most {worst_bytes:.3} off");
    assert!(worst_bytes < 0.1, "a size {worst_bytes:.3} off");
}

fn options(rmse: f64, rows: SampleRows) -> TargetOptions {
    let compress = CompressOptions {
        quantize: Some(0.02),
        ..Default::default()
    };
    let mut opts = TargetOptions::new(
        Target::Rmse(rmse),
        Some(sssfactor::model::Method::Tucker),
        (Some(8), Some(4)),
        compress,
        Default::default(),
    );
    opts.sweep_rows = rows;
    opts
}

fn encoded(model: &AnyModel) -> Vec<u8> {
    let mut out = Vec::new();
    match model {
        AnyModel::Tucker(m) => m.write_to(&mut out),
        AnyModel::Nmf(m) => m.write_to(&mut out),
    }
    .unwrap();
    out
}

#[test]
fn a_search_on_a_sample_chooses_no_larger_a_file_that_meets_its_target() {
    let data = dataset();
    let values = common::read_all(&data);
    let dir = tempfile::tempdir().unwrap();
    let quiet = common::hidden();
    // the most accurate candidate's RMSE, and targets between it and the
    // least accurate one's (some met by the paper's model, some only with
    // exit terms)
    let targets = [3e-3, 1.5e-3, 8e-4, 5e-4, 3e-4];
    let mut same = 0;
    for rmse in targets {
        let every = target::search(&data, &options(rmse, SampleRows::Every), dir.path(), &quiet);
        let sample = target::search(
            &data,
            &options(rmse, SampleRows::Stride(4)),
            dir.path(),
            &quiet,
        );
        let (every, sample) = match (every, sample) {
            (Ok(e), Ok(s)) => (e, s),
            (Err(_), Err(_)) => continue,
            (e, s) => panic!(
                "target {rmse}: every row {:?}, a sample {:?}",
                e.err(),
                s.err()
            ),
        };
        let AnyModel::Tucker(m) = &sample.model else {
            panic!("tucker only")
        };
        let measured = common::rmse(m.decode_all().as_slice().unwrap(), &values);
        assert!(
            measured <= rmse,
            "target {rmse}: the sample's choice decodes to RMSE {measured:.5e}"
        );
        let (e, s) = (encoded(&every.model), encoded(&sample.model));
        assert!(
            s.len() <= e.len(),
            "target {rmse}: {} bytes on a sample, {} on every row",
            s.len(),
            e.len()
        );
        same += usize::from(s == e);
    }
    // the sample's estimates are close enough that most choices are the
    // very file (the rest are smaller files that also meet the target)
    assert!(
        same >= 3,
        "only {same} of {} choices the same file",
        targets.len()
    );
}
