//! The full-matrix layout (H, W, H, W, C), windowed while streaming, gives the
//! model of the offset dataset it corresponds to.

mod common;

use common::*;
use sssfactor::dataset::{FullWindow, Layout, MemoryDataset, NpyDataset, RowSource, Shape, npy};
use sssfactor::synth::{Pattern, Synthetic};

/// Writes the full matrix (H, W, H, W, C) of the synthetic material.
fn write_full_matrix(path: &std::path::Path, h: usize, w: usize, c: usize) {
    // Rd(xi, xo) for every pair, from a window covering the whole sample
    let wide = Synthetic::new((h, w), (2 * h - 1, 2 * w - 1), c, Pattern::Chessboard(2));
    let wide_rows = read_all(&wide);
    let wide_len = wide.shape().row_len();
    let mut bytes = npy::write_header_f32(&Shape::new(h, w, h, w, c));
    for r in 0..h * w {
        let (iy, ix) = (r / w, r % w);
        for oy in 0..h {
            for ox in 0..w {
                let (dy, dx) = (oy + h - 1 - iy, ox + w - 1 - ix);
                for ch in 0..c {
                    let v = wide_rows[r * wide_len + (dy * (2 * w - 1) + dx) * c + ch];
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
    }
    std::fs::write(path, &bytes).unwrap();
}

#[test]
fn full_matrix_input_gives_the_offset_dataset_model() {
    let (h, w, c) = (10usize, 8usize, 3usize);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.npy");
    write_full_matrix(&path, h, w, c);
    // an offset dataset's parser refuses it (even "kernel"), the full one takes it
    assert!(NpyDataset::open(&path).is_err());
    let full = FullWindow::new(
        NpyDataset::open_layout(&path, Layout::Full).unwrap(),
        (5, 7),
    )
    .unwrap();
    let offset = Synthetic::new((h, w), (5, 7), c, Pattern::Chessboard(2));
    let direct = MemoryDataset::new(offset.shape(), read_all(&offset)).unwrap();
    assert_eq!(
        read_all(&full),
        direct.data(),
        "the window cut from the full matrix"
    );
    let (a, b) = (compress(&full, 4, 2), compress(&direct, 4, 2));
    assert_eq!((a.f, a.h, a.beta, a.row_max), (b.f, b.h, b.beta, b.row_max));
    // an even window is refused naming the setting (the binary's --kernel
    // parser refuses it before: tests/cli.rs)
    let err = FullWindow::new(
        NpyDataset::open_layout(&path, Layout::Full).unwrap(),
        (4, 5),
    )
    .err()
    .unwrap();
    assert!(
        matches!(
            err,
            sssfactor::Error::Option {
                option: sssfactor::Setting::Kernel,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn compress_and_eval_take_the_full_layout_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let (full, model) = (dir.path().join("full.npy"), dir.path().join("m.sssf"));
    write_full_matrix(&full, 9, 6, 3);
    let run = common::cli::run;
    let (f, m) = (full.to_str().unwrap(), model.to_str().unwrap());
    let c = run(&[
        "compress", f, "--layout", "full", "--kernel", "5", "-o", m, "-T", "3", "--json",
    ]);
    assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
    let e = run(&[
        "eval",
        m,
        "--against",
        f,
        "--layout",
        "full",
        "--kernel",
        "5",
        "--json",
    ]);
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let (c, e): (serde_json::Value, serde_json::Value) = (
        serde_json::from_slice(&c.stdout).unwrap(),
        serde_json::from_slice(&e.stdout).unwrap(),
    );
    let (a, b) = (c["rmse"].as_f64().unwrap(), e["rmse"].as_f64().unwrap());
    assert!((a - b).abs() <= 1e-9 * a.max(1e-30), "{a} vs {b}");
    // without the window the full matrix is refused with the option named
    let r = run(&["compress", f, "--layout", "full", "-o", m, "--force"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--kernel"));
}
