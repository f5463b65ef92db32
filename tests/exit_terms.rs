//! Exit terms (`compress --exit-terms S`): data made of a model plus exact
//! exit structure is recovered to rounding, whether the basis comes from
//! every exit point or from patches of them; the exit terms never make a
//! model worse; files with them decode, answer point queries and report
//! their error as `eval` measures it (tests/format.rs decodes them with
//! the independent decoder too).

mod common;

use common::cli::{ok, run, s, simulate};
use common::hidden;
use sssfactor::dataset::MemoryDataset;
use sssfactor::model::{AnyModel, Model};
use sssfactor::pipeline::{self, CompressOptions, ModelRows, exit_fit};

/// A dataset of `model`'s decoded values plus exact rank-`terms` exit
/// structure: u sharp (a random sign pattern on the grid, as veins and
/// borders are), v smooth and positive.
fn with_exit_structure(model: &Model, terms: usize, size: f32) -> MemoryDataset {
    let shape = model.shape();
    let (h, w, kh, kw, c) = (
        shape.h as i64,
        shape.w as i64,
        shape.kh as i64,
        shape.kw as i64,
        shape.channels(),
    );
    let mut rng = sssfactor::rng::SplitMix64(11);
    let u: Vec<f64> = (0..h * w * terms as i64)
        .map(|_| if rng.next_unit() < 0.5 { -1.0 } else { 1.0 })
        .collect();
    let mut data = common::read_all(&ModelRows(model));
    for (r, row) in data.chunks_mut(shape.row_len()).enumerate() {
        let (iy, ix) = (r as i64 / w, r as i64 % w);
        for dy in 0..kh {
            for dx in 0..kw {
                let (oy, ox) = (iy + dy - kh / 2, ix + dx - kw / 2);
                if !((0..h).contains(&oy) && (0..w).contains(&ox)) {
                    continue;
                }
                let radius = ((dy - kh / 2).pow(2) + (dx - kw / 2).pow(2)) as f64;
                for ch in 0..c {
                    let mut e = 0.0;
                    for s in 0..terms {
                        let v = (-radius / (2.0 + 3.0 * s as f64)).exp() * (1.0 + 0.2 * ch as f64);
                        e += u[((oy * w + ox) as usize) * terms + s] * v;
                    }
                    row[((dy * kw + dx) as usize) * c + ch] += size * e as f32;
                }
            }
        }
    }
    MemoryDataset::new(shape, data).unwrap()
}

fn opts(t: usize, p: usize) -> CompressOptions {
    CompressOptions {
        terms: t,
        degree: p,
        ..Default::default()
    }
}

#[test]
fn a_model_plus_exact_exit_structure_is_recovered_to_rounding() {
    let base = common::low_rank_dataset(64, 64, 11, 3);
    let (model, _) = pipeline::compress(&base, &opts(3, 2), &hidden()).unwrap();
    let data = with_exit_structure(&model, 2, 0.01);
    let rms = {
        let all = common::read_all(&data);
        (all.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / all.len() as f64).sqrt()
    };
    // the basis sample is the same under any budget, and so is the model
    let mut first: Option<Vec<u8>> = None;
    for budget in [1u64 << 30, 32 << 20] {
        let (fitted, stats) =
            exit_fit::fit(model.clone(), &data, 2, None, budget, &hidden(), &|| Ok(())).unwrap();
        assert!(stats.kept, "budget {budget}");
        // the exit points whose whole window of entries is on the grid
        let interior = (64 - 10) * (64 - 10);
        assert_eq!(stats.sample_points, interior, "budget {budget}");
        let mut bytes = Vec::new();
        fitted.write_to(&mut bytes).unwrap();
        match &first {
            None => first = Some(bytes),
            Some(b) => assert!(*b == bytes, "the file differs under budget {budget}"),
        }
        let rmse = fitted.header.fit.rmse;
        assert!(
            rmse <= 1e-6 * rms,
            "budget {budget}: RMSE {rmse} against data RMS {rms} (the paper's part alone: {})",
            common::rmse(
                &common::read_all(&data),
                &common::read_all(&ModelRows(&model))
            )
        );
        assert_eq!(fitted.header.exit_terms, 2);
    }
}

#[test]
fn exit_terms_never_make_a_model_worse_and_report_what_eval_measures() {
    let tmp = tempfile::tempdir().unwrap();
    for (preset, seed) in [
        ("veined-marble", "1"),
        ("chessboard8", "2"),
        ("marble", "3"),
    ] {
        let npy = s(&tmp.path().join(format!("{preset}.npy")));
        ok(&run(&[
            "simulate", preset, "-o", &npy, "--grid", "24", "--kernel", "9", "--seed", seed, "-q",
        ]));
        let data = sssfactor::dataset::NpyDataset::open(std::path::Path::new(&npy)).unwrap();
        for (t, p, e) in [(2, 1, 1), (6, 3, 4)] {
            let plain = common::compress(&data, t, p);
            let (model, _) = pipeline::compress(
                &data,
                &CompressOptions {
                    exit_terms: e,
                    ..opts(t, p)
                },
                &hidden(),
            )
            .unwrap();
            let (before, after) = (plain.header.fit.rmse, model.header.fit.rmse);
            assert!(
                after <= before,
                "{preset} T={t} P={p} S={e}: {after} > {before}"
            );
            // what the header says is what the file decodes to
            let decoded = common::read_all(&ModelRows(&model));
            let measured = common::rmse(&common::read_all(&data), &decoded);
            assert!(
                (measured - after).abs() <= 1e-9 * after,
                "{preset}: header {after}, measured {measured}"
            );
            if model.header.exit_terms > 0 {
                assert!(
                    after < 0.95 * before,
                    "{preset} S={e}: {after} against {before}"
                );
            }
        }
    }
}

#[test]
fn exit_term_files_round_trip_and_answer_point_queries_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let npy = s(&tmp.path().join("v.npy"));
    simulate("veined-marble", &npy, 20, 7);
    for quantize in ["off", "auto"] {
        let sssf = tmp.path().join(format!("m-{quantize}.sssf"));
        let out = ok(&run(&[
            "compress",
            &npy,
            "-o",
            &s(&sssf),
            "-T",
            "4",
            "-P",
            "2",
            "--exit-terms",
            "3",
            "--quantize",
            quantize,
            "--json",
            "-q",
        ]));
        assert_eq!(
            out["passes"], 3,
            "one pass more than the paper's model (the fitting pass projects onto v)"
        );
        let model = AnyModel::open(&sssf).unwrap();
        let AnyModel::Tucker(m) = &model else {
            panic!("a tucker model")
        };
        assert_eq!(m.header.exit_terms, 3);
        // a file read writes back to the same bytes
        let mut bytes = Vec::new();
        m.write_to(&mut bytes).unwrap();
        assert_eq!(bytes, std::fs::read(&sssf).unwrap(), "{quantize}");
        // point queries equal the decoded rows, bit for bit, border included
        let shape = m.shape();
        let (kh, kw, c) = (shape.kh as i64, shape.kw as i64, shape.channels());
        for (iy, ix) in [(0usize, 0usize), (0, 19), (7, 3), (19, 19), (10, 10)] {
            let row = m.decode_row(iy, ix);
            for dy in 0..kh {
                for dx in 0..kw {
                    for ch in 0..c {
                        let xo = (iy as i64 + dy - kh / 2, ix as i64 + dx - kw / 2);
                        let got = m.rd((iy, ix), xo, ch);
                        let want = row[[dy as usize, dx as usize, ch]];
                        assert_eq!(got.to_bits(), want.to_bits(), "({iy},{ix}) {dy} {dx} {ch}");
                    }
                }
            }
        }
        // many rows at once (decode, eval) are each row's bits, from any row
        let (len, w) = (shape.row_len(), shape.w as usize);
        for (first, count) in [(0, shape.rows()), (5, 37)] {
            let mut many = vec![0.0f32; count * len];
            m.reconstruct_rows(first, &mut m.scratch(), &mut many);
            for (i, got) in many.chunks_exact(len).enumerate() {
                let want = m.decode_row((first + i) / w, (first + i) % w);
                let same = got
                    .iter()
                    .zip(want.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "row {} of rows from {first}", first + i);
            }
        }
        // eval measures the header's error
        let report = common::cli::eval_json(&sssf, &npy);
        let header = m.header.fit.rmse;
        let rmse = report["rmse"].as_f64().unwrap();
        assert!(
            (rmse - header).abs() <= 1e-9 * header,
            "{quantize}: {rmse} against {header}"
        );
    }
}

/// The veined-marble preset simulated at 32 x 32 lights, 9 x 9, in `dir`.
fn veined(dir: &std::path::Path) -> sssfactor::dataset::NpyDataset {
    let npy = s(&dir.join("v.npy"));
    simulate("veined-marble", &npy, 32, 9);
    sssfactor::dataset::NpyDataset::open(std::path::Path::new(&npy)).unwrap()
}

#[test]
fn quantized_exit_terms_hold_their_budget_and_shrink_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let data = veined(tmp.path());
    let fit = |quantize: Option<f64>| {
        let (model, _) = pipeline::compress(
            &data,
            &CompressOptions {
                exit_terms: 6,
                quantize,
                ..opts(8, 3)
            },
            &hidden(),
        )
        .unwrap();
        let mut bytes = Vec::new();
        model.write_to(&mut bytes).unwrap();
        (model, bytes.len())
    };
    let budget = sssfactor::quant::DEFAULT_BUDGET;
    let (plain, plain_bytes) = fit(None);
    let (quantized, quantized_bytes) = fit(Some(budget));
    assert_eq!(quantized.header.exit_terms, 6);
    let q = quantized.header.quantization.as_ref().unwrap();
    assert!(q.exit_u_step > 0.0 && q.exit_v_steps.len() == 6);
    assert!(
        q.exit_added_mse_fraction > 0.0 && q.exit_added_mse_fraction <= budget,
        "u's rounding added {} of the MSE",
        q.exit_added_mse_fraction
    );
    // the Tucker terms' and the exit terms' budgets together
    let (a, b) = (quantized.header.fit.rmse, plain.header.fit.rmse);
    assert!(
        a * a <= b * b * (1.0 + 2.5 * budget),
        "quantized {a} against f32 {b}"
    );
    assert!(
        quantized_bytes * 3 < plain_bytes,
        "{quantized_bytes} against {plain_bytes} bytes"
    );
    // and the header's error is the file's
    let decoded = common::read_all(&ModelRows(&quantized));
    let measured = common::rmse(&common::read_all(&data), &decoded);
    assert!((measured - a).abs() <= 1e-9 * a);
}

#[test]
fn a_stop_request_ends_the_exit_stage_with_its_error() {
    let base = common::low_rank_dataset(24, 24, 7, 2);
    let (model, _) = pipeline::compress(&base, &opts(2, 1), &hidden()).unwrap();
    let data = with_exit_structure(&model, 1, 0.01);
    // asked between stages and chunks: stop at each of the first asks (the
    // basis, the projection's chunk, before and after the measuring pass)
    for at in [1, 2, 3, 4] {
        let asked = std::cell::Cell::new(0);
        let stop = || {
            asked.set(asked.get() + 1);
            if asked.get() >= at {
                Err(sssfactor::Error::Interrupted { checkpoint: None })
            } else {
                Ok(())
            }
        };
        let out = exit_fit::fit(model.clone(), &data, 1, None, 1 << 30, &hidden(), &stop);
        assert!(
            matches!(out, Err(sssfactor::Error::Interrupted { .. })),
            "stop at ask {at}: {:?}",
            out.map(|(m, _)| m.header.exit_terms)
        );
    }
}

#[test]
fn hard_cases_stay_finite_and_never_worse_with_exit_terms() {
    use sssfactor::dataset::RowSource;
    use sssfactor::synth::{Pattern, Synthetic};
    let s = Synthetic::new((10, 9), (5, 5), 3, Pattern::Chessboard(2));
    let (shape, data) = (s.shape(), common::read_all(&s));
    let len = shape.row_len();
    let mut cases: Vec<(&str, Vec<f32>)> = vec![("zeros", vec![0.0; data.len()])];
    let mut one = vec![0.0f32; data.len()];
    one[17 * len..18 * len].copy_from_slice(&data[17 * len..18 * len]);
    cases.push(("a single bright row", one));
    let mut constant = data.clone();
    for r in 5..20 {
        constant[r * len..(r + 1) * len].fill(0.25);
    }
    cases.push(("constant rows", constant));
    for scale in [1e-30f32, 1e30] {
        cases.push((
            if scale < 1.0 {
                "scale 1e-30"
            } else {
                "scale 1e30"
            },
            data.iter().map(|&v| v * scale).collect(),
        ));
    }
    let mut spread = data.clone();
    for r in 0..shape.rows() {
        let k = 10f32.powf(-30.0 + 60.0 * r as f32 / shape.rows() as f32);
        spread[r * len..(r + 1) * len]
            .iter_mut()
            .for_each(|v| *v *= k);
    }
    cases.push(("rows from 1e-30 to 1e30", spread));
    for (name, values) in cases {
        let d = MemoryDataset::new(shape, values).unwrap();
        for quantize in [None, Some(sssfactor::quant::DEFAULT_BUDGET)] {
            let (plain, _) = pipeline::compress(
                &d,
                &CompressOptions {
                    quantize,
                    ..opts(3, 2)
                },
                &hidden(),
            )
            .unwrap();
            let (model, _) = pipeline::compress(
                &d,
                &CompressOptions {
                    exit_terms: 3,
                    quantize,
                    ..opts(3, 2)
                },
                &hidden(),
            )
            .unwrap_or_else(|e| panic!("{name}: {e}"));
            let decoded = common::read_all(&ModelRows(&model));
            let umax = model
                .exit
                .as_ref()
                .map_or(0.0, |e| e.u.iter().fold(0.0f32, |m, x| m.max(x.abs())));
            let bad = decoded.iter().filter(|v| !v.is_finite()).count();
            assert!(
                bad == 0,
                "{name} {quantize:?}: {bad} non-finite values (largest |u| {umax}, S = {}, paper {})",
                model.header.exit_terms,
                common::read_all(&ModelRows(&plain))
                    .iter()
                    .all(|v| v.is_finite())
            );
            let (a, b) = (model.header.fit.rmse, plain.header.fit.rmse);
            assert!(
                a.is_finite() && a <= b,
                "{name} {quantize:?}: {a} against {b}"
            );
        }
    }
}

/// A round whose error the projection predicts over the file's budget is
/// not measured (issue 34): the prediction is the error the file decodes
/// to, computed here from decoded arrays.
#[test]
fn the_projection_predicts_the_error_a_quantized_file_decodes_to() {
    let tmp = tempfile::tempdir().unwrap();
    let data = veined(tmp.path());
    let budget = sssfactor::quant::DEFAULT_BUDGET;
    let (model, _) = pipeline::compress(
        &data,
        &CompressOptions {
            quantize: Some(pipeline::tucker_share(budget)),
            ..opts(8, 3)
        },
        &hidden(),
    )
    .unwrap();
    let request = |file_budget| exit_fit::Request {
        terms: 6,
        u_budget: Some(budget * pipeline::EXIT_U_SHARE),
        file_budget,
        mem_budget: 1 << 30,
        ..Default::default()
    };
    let fit = |file_budget| {
        exit_fit::fit_with(
            model.clone(),
            &data,
            &request(file_budget),
            &hidden(),
            &|| Ok(()),
        )
        .unwrap()
    };
    let (measured, stats) = fit(None);
    assert!(stats.measured && stats.kept);
    // a budget far below what any file reaches: predicted, not measured
    let (predicted, stats) = fit(Some(1e-9));
    assert!(!stats.measured && stats.kept);
    assert_eq!(stats.passes, 1, "the projection only");
    let (a, b) = (
        measured.header.quantization.as_ref().unwrap(),
        predicted.header.quantization.as_ref().unwrap(),
    );
    assert!(b.added_mse_fraction > 1e-9);
    // the decoded file's own error against the data, and the model's
    // error without quantizing as both state it
    let decoded = common::read_all(&ModelRows(&measured));
    let rmse = common::rmse(&common::read_all(&data), &decoded);
    let n = decoded.len() as f64;
    let predicted_sse = b.unquantized.rmse.powi(2) * n * (1.0 + b.added_mse_fraction);
    let sse = rmse * rmse * n;
    assert!(
        (predicted_sse - sse).abs() <= 1e-5 * sse,
        "predicted {predicted_sse}, decoded {sse}"
    );
    assert!((a.added_mse_fraction - b.added_mse_fraction).abs() <= 1e-4 * a.added_mse_fraction);
}
