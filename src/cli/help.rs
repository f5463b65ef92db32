//! The long help of each command: examples and what it writes, shown
//! after its options by `--help`.

pub const EXIT_CODES: &str = "\
Exit status: 0 success, 1 error (the message names the file, row or option), \
2 usage error, 75 a compression interrupted by SIGINT/SIGTERM with its checkpoint \
saved (continue with --resume), 130/143 a second signal. A panic (101) is always \
a bug: please report it.";

/// The exit status of a command that keeps no checkpoint.
pub const EXIT_STATUS: &str = "\
Exit status: 0 success, 1 error (the message names the file, row or option), \
2 usage error, 130/143 interrupted by SIGINT/SIGTERM (nothing half-written is \
left). A panic (101) is always a bug: please report it.";

pub const CONVERT_EXAMPLES: &str = "\
Examples:
  sssfactor convert capture/ -o marble.npy --kernel 31
  sssfactor convert capture/ -o marble.npy --kernel 31 --on-bad-image zero --json
  sssfactor compress capture/ -o marble.sssf --kernel 31 -T 15 -P 4     straight to a factored file

Each image is cropped to a KxK window centred on its light position (rounded
to the nearest pixel, ties to even); pixels past the image edge are 0. Rows
follow the light grid (row iy, column ix). Images are decoded in parallel,
a block of rows at a time, under --mem-budget; the dataset appears complete
or not at all.

Exit status: 0 success, 1 error (the message names the file or manifest key), \
2 usage error. A panic (101) is always a bug: please report it.";

pub const SIMULATE_EXAMPLES: &str = "\
Examples:
  sssfactor simulate --list
  sssfactor simulate chessboard4 -o chess.npy
  sssfactor simulate veined-marble -o capture/            a capture folder, as a rig leaves
  sssfactor simulate veined-marble -o marble.npy --grid 256 --kernel 31 --seed 2
  sssfactor simulate --print marble > my-scene.toml     then edit, and:
  sssfactor simulate my-scene.toml -o mine.npy --json

A scene declares the sample ([sample] grid, pixel_pitch_mm, kernel), its
materials ([materials.NAME] sigma_a, sigma_s_prime per channel in 1/mm, eta),
a [layout] (uniform, chessboard, marble) and [effects]: light_jitter,
diffusion (the dipole; required), veins, blur, noise, applied in that order.
Undeclared effects are not computed.
See docs/simulate.md.

Exit status: 0 success, 1 error (the message names the key and line), \
2 usage error. A panic (101) is always a bug: please report it.";

pub const COMPRESS_EXAMPLES: &str = "\
Examples:
  sssfactor compress marble.npy -o marble.sssf                 T = 15, P = 2, 8 exit terms, 1 GiB budget
  sssfactor compress marble.npy -o paper.sssf -T 15 -P 4 --exit-terms 0   the paper's model
  sssfactor compress marble.npy -o small.sssf -T 8 -P 2        smaller file, larger error
  sssfactor compress big.npy -o big.sssf --mem-budget 4G       a dataset larger than RAM
  sssfactor compress full.npy --layout full --kernel 31 -o m.sssf
  sssfactor compress marble.npy -o ref.sssf --solver rank1     the paper's solver (slow)
  sssfactor compress marble.npy -o m.sssf --target-rmse 1e-3   the smallest file meeting an RMSE
  sssfactor compress marble.npy -o r.sssf --target-render-psnr 48   ... whose spot render meets a PSNR
  sssfactor compress marble.npy -o p.sssf --method peers -T 8  the Peers et al. 2006 baseline

Then: sssfactor eval marble.sssf --against marble.npy; sssfactor inspect marble.sssf.
With --json the summary (passes, seconds, bytes_read, solver, rmse, psnr,
compression_ratio, ...) is printed on stdout as JSON.

Interrupted runs: Ctrl-C (or SIGTERM) saves progress to OUTPUT.ckpt and exits
with status 75; a second Ctrl-C quits at once (status 130). Continue with the
same command plus --resume: the result is byte-identical to an uninterrupted
run. After a crash or SIGKILL, --resume continues from the last checkpoint
(at most --checkpoint-every seconds of work lost). A --target-* run keeps
every finished fit in OUTPUT.ckpt and resumes the same way (its sweep and
the fit in progress are done again).

Exit status: 0 success, 1 error (the message names the file, row or option), \
2 usage error, 75 interrupted with a checkpoint saved (resume with --resume).
A panic (101) is always a bug: please report it.";

pub const SWEEP_EXAMPLES: &str = "\
Examples:
  sssfactor sweep marble.npy -o sweep/                         T 1,2,4,8,15,25,40 x P 1,2,4,7
  sssfactor sweep marble.npy -T 1,2,3,4,6,8 -P 1,2,3 -o sweep/ --json
  sssfactor sweep marble.npy -o sweep/ --keep-models           also every model file
  sssfactor compress marble.npy -o m.sssf --target-rmse 1e-3   let compress choose

One factorization at the largest T serves every T (the terms are nested), and
one QR per row and T serves every P: the sweep makes the solver's passes plus
one. It writes DIR/sweep.csv and DIR/sweep.json (T, P, rmse, psnr,
relative_rmse, max_abs_err, bytes, compression_ratio, compress_seconds,
decode_seconds, pareto_bytes, pareto_seconds) and plots as PNG and SVG:
rmse_vs_T, ratio_vs_T, rmse_vs_P, pareto_bytes, pareto_seconds.
Errors and bytes are those of the files `compress -T T -P P --exit-terms 0`
writes (the paper's model; compress's default adds 8 exit terms); times are modelled
from the sweep's own measurements (see sweep.json's timing).

Exit status: 0 success, 1 error (the message names the file or option), \
2 usage error. A panic (101) is always a bug: please report it.";

pub const EXPORT_EXAMPLES: &str = "\
Examples:
  sssfactor export marble.sssf -o marble-export/ --pixel-size 0.5
  sssfactor export marble.npy -o maps/ --for maps
  cd marble-export && pbrt scene.pbrt          # pbrt-v4
  cd marble-export && mitsuba scene.xml        # Mitsuba 3
  blender -b -P marble-export/scene.py         # Blender Cycles

Each light point's row is fitted, channel by channel, with the classical
dipole (Jensen et al. 2001) sampled at the window's pixel centres; the maps
are H x W, RGB, float EXR: albedo.exr the fitted profile's total diffuse
reflectance, mfp.exr its mean free path 1/sigma_t' in --pixel-size units,
reduced_albedo.exr sigma_s'/sigma_t', diffusion_length.exr 1/sigma_tr (how
far light spreads), fit_error.exr |fit - row| / |row|
(what one homogeneous profile per point cannot represent: veins, borders).

Exit status: 0 success, 1 error (the message names the file or key), \
2 usage error. A panic (101) is always a bug: please report it.";

pub const RENDER_EXAMPLES: &str = "\
Examples:
  sssfactor render --example > spot.toml                       a complete scene to start from
  sssfactor render spot.toml --material marble.npy -o ref.exr --png ref.png
  sssfactor render spot.toml --material marble.sssf -o test.exr --png test.png --white 0.05
  sssfactor compare ref.exr test.exr --diff diff.png --scale 5

The image is the light grid seen from straight above: pixel (x, y) is light
point (iy = y, ix = x), and Lo(xo) = sum over lit xi of E(xi) Rd(xi, xo) dA
with xo = xi + (dx - KW//2, dy - KH//2). Only points with irradiance are
read or reconstructed (--json: rows_evaluated, seconds). Scene positions are
in sample widths, so one scene serves a material of any grid size.

Exit status: 0 success, 1 error (the message names the file or key), \
2 usage error. A panic (101) is always a bug: please report it.";

pub const COMPARE_EXAMPLES: &str = "\
Examples:
  sssfactor compare-methods chess.npy -o compare/
  sssfactor compare-methods marble.npy -o compare/ --ranks 1,2,4,8 -T 1,2,4,8,15 -P 2 --json

For each method and parameter: a compress (tucker: every -T with every -P;
peers and nmf: every --ranks K, per channel), then its file bytes, RMSE,
PSNR, compression seconds, decode seconds (every entry reconstructed in
memory) and albedo seconds. Then RMSE at matched size (at --sizes, default
six sizes spread over the range all methods cover) and size and times at
matched RMSE (six levels likewise), interpolated log-log along each
method's front of RMSE against bytes (never extrapolated): DIR/tables.md,
DIR/compare.json, DIR/rmse_vs_bytes.png and .svg.

Exit status: 0 success, 1 error (the message names the file or option), \
2 usage error. A panic (101) is always a bug: please report it.";
