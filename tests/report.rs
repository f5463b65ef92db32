//! The HTML reports, read as a person's browser reads them: headless
//! Chromium loads each page, every image in it decodes, the tables it shows
//! hold the numbers of the run's JSON, and a screenshot of it is not blank.
//! The same tables are checked in the written file too, so the numbers hold
//! where no browser is installed; the browser checks are then skipped,
//! saying so, unless SSSFACTOR_REQUIRE_BROWSER is set (CI sets it where it
//! installed Chromium), when a missing browser fails the test.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::cli::{ok, run, s, usage_error};
use serde_json::Value;

/// The browser: $SSSFACTOR_CHROMIUM, or chromium / chromium-browser /
/// google-chrome on the PATH.
fn browser() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("SSSFACTOR_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .find_map(|name| common::on_path(name))
}

/// The browser, or None after saying why the browser checks are skipped
/// (a failure where SSSFACTOR_REQUIRE_BROWSER is set).
fn browser_or_skip() -> Option<PathBuf> {
    let found = browser();
    if found.is_none() {
        common::skips::skipped(
            "browser",
            "the reports in a browser (checked without one); no chromium on the PATH",
        );
    }
    found
}

/// Runs headless Chromium with `args` on `page`, its stdout, within
/// [`common::cli::PATIENCE`].
fn chromium(browser: &Path, profile: &Path, args: &[&str], page: &Path) -> String {
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    let child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--no-first-run",
            &format!("--user-data-dir={}", profile.display()),
        ])
        .args(args)
        .arg(&url)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the browser starts");
    String::from_utf8(common::cli::finish(child, "chromium").stdout).expect("the DOM is text")
}

/// What the browser saw of a page after loading it.
struct Seen {
    /// The DOM after load, as the browser serializes it.
    dom: String,
    /// (natural width, natural height) of every image, 0 x 0 when it did
    /// not decode.
    images: Vec<(u32, u32)>,
    /// The screenshot's RGB(A) pixels and channels per pixel.
    shot: (Vec<u8>, usize),
}

/// Loads `report` in the browser: once a copy that, on load, writes each
/// image's natural size into the DOM (the report itself runs no script),
/// dumping the DOM; once the report itself, for a screenshot.
fn open_in_browser(browser: &Path, report: &Path) -> Seen {
    let tmp = tempfile::tempdir().unwrap();
    let html = std::fs::read_to_string(report).unwrap();
    let probe = "<script>window.addEventListener('load', () => { \
        document.body.dataset.sizes = [...document.images] \
        .map(i => (i.complete ? i.naturalWidth : 0) + 'x' + (i.complete ? i.naturalHeight : 0)) \
        .join(' '); });</script></body>";
    assert!(html.contains("</body>"));
    let copy = tmp.path().join("probe.html");
    std::fs::write(&copy, html.replace("</body>", probe)).unwrap();
    let dom = chromium(
        browser,
        &tmp.path().join("profile"),
        &["--virtual-time-budget=10000", "--dump-dom"],
        &copy,
    );
    let sizes = attribute(&dom, "data-sizes").unwrap_or_else(|| panic!("no sizes: {dom:.300}"));
    let images = sizes
        .split_whitespace()
        .map(|wh| {
            let (w, h) = wh.split_once('x').unwrap();
            (w.parse().unwrap(), h.parse().unwrap())
        })
        .collect();
    let shot_path = tmp.path().join("shot.png");
    chromium(
        browser,
        &tmp.path().join("profile"),
        &[
            "--window-size=1280,1600",
            &format!("--screenshot={}", shot_path.display()),
        ],
        report,
    );
    Seen {
        dom,
        images,
        shot: decode_png(&shot_path),
    }
}

fn attribute(dom: &str, name: &str) -> Option<String> {
    let at = dom.find(&format!("{name}=\""))? + name.len() + 2;
    Some(dom[at..at + dom[at..].find('"')?].to_string())
}

fn decode_png(path: &Path) -> (Vec<u8>, usize) {
    let (pixels, c, _) = common::read_png(path);
    (pixels, c)
}

/// The rows of the table with `id` (header row excluded), each a list of
/// cell texts, from HTML as written or as a browser serializes it.
fn table(html: &str, id: &str) -> Vec<Vec<String>> {
    let start = html
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("no table {id}"));
    let body = &html[start..start + html[start..].find("</table>").unwrap()];
    let body = &body[body.find("<tbody>").expect("a tbody")..];
    body.split("<tr>")
        .skip(1)
        .map(|row| {
            row.split("<td>")
                .skip(1)
                .map(|cell| {
                    let text = &cell[..cell.find("</td>").unwrap()];
                    text.replace("&lt;", "<")
                        .replace("&gt;", ">")
                        .replace("&amp;", "&")
                })
                .collect()
        })
        .collect()
}

/// `cell`, a number printed from `value`, is within `tolerance` of it (the
/// precision it is printed to).
fn shows(cell: &str, value: f64, tolerance: f64, what: &str) {
    let shown: f64 = cell
        .parse()
        .unwrap_or_else(|_| panic!("{what}: '{cell}' is not a number"));
    assert!(
        (shown - value).abs() <= tolerance,
        "{what}: the page shows {cell}, the JSON says {value}"
    );
}

/// A page's images all decoded, their count and sizes as expected, and
/// its screenshot is not blank.
fn check_seen(seen: &Seen, report: &Path, images: usize) {
    assert_eq!(
        seen.images.len(),
        images,
        "{}: {:?}",
        report.display(),
        seen.images
    );
    for (i, &(w, h)) in seen.images.iter().enumerate() {
        assert!(
            w > 0 && h > 0,
            "{}: image {i} did not load",
            report.display()
        );
    }
    let (pixels, c) = &seen.shot;
    let total = pixels.len() / c;
    let inked = pixels
        .chunks_exact(*c)
        .filter(|p| p[..3].iter().any(|&v| v < 200))
        .count();
    let mut colours: Vec<&[u8]> = pixels.chunks_exact(*c).collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(
        inked * 100 > total && colours.len() > 100,
        "{}: the screenshot looks blank ({inked} of {total} pixels inked, {} colours)",
        report.display(),
        colours.len()
    );
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The checks of one report: its tables against `tables` (applied to the
/// file as written and, where a browser runs, to the DOM it loaded), then
/// the browser's images and screenshot.
fn check_report(report: &Path, images: usize, tables: impl Fn(&str)) {
    let html = std::fs::read_to_string(report).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>") && html.trim_end().ends_with("</html>"));
    assert!(
        !html.contains("<script") && !html.contains("http://") && !html.contains("https://"),
        "{}: a report loads nothing from elsewhere and runs no script",
        report.display()
    );
    tables(&html);
    if let Some(b) = browser_or_skip() {
        let seen = open_in_browser(&b, report);
        tables(&seen.dom);
        check_seen(&seen, report, images);
    }
}

#[test]
fn demo_sweep_and_compare_methods_reports_show_their_numbers_in_a_browser() {
    let tmp = tempfile::tempdir().unwrap();
    let demo = tmp.path().join("demo");
    let out = run(&["demo", "-o", &s(&demo), "-q"]);
    ok(&out);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    // demo: its table is the one it prints; two plots of its files, and
    // four rows of renders (the data, the file, the difference)
    check_report(&demo.join("report.html"), 14, |html| {
        let rows = table(html, "files");
        assert_eq!(rows.len(), 4);
        for row in rows {
            let printed = stdout
                .lines()
                .map(|l| l.split_whitespace().collect::<Vec<_>>())
                .find(|l| l.len() == row.len() && l[..2] == [&row[0][..], &row[1][..]])
                .unwrap_or_else(|| panic!("no printed row for {row:?}: {stdout}"));
            assert_eq!(printed, row, "the page's row and the printed one");
        }
    });
    let data = s(&demo.join("demo.npy"));
    let sweep = tmp.path().join("sweep");
    ok(&run(&[
        "sweep",
        &data,
        "-T",
        "1,2,4",
        "-P",
        "1,2",
        "-o",
        &s(&sweep),
        "-q",
    ]));
    let json = read_json(&sweep.join("sweep.json"));
    // five charts; renders of at most three front files, each quantized too
    let front = json["points"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["pareto_bytes"] == true)
        .count()
        .min(3);
    let check_points = |html: &str, id: &str, points: &Value| {
        let rows = table(html, id);
        let points = points.as_array().unwrap();
        assert_eq!(rows.len(), points.len(), "{id}");
        for (row, p) in rows.iter().zip(points) {
            assert_eq!(row[0], p["T"].to_string());
            assert_eq!(row[1], p["P"].to_string());
            assert_eq!(row[2], p["bytes"].to_string());
            let rmse = p["rmse"].as_f64().unwrap();
            shows(&row[4], rmse, 5e-5 * rmse, "RMSE");
            shows(&row[5], p["psnr"].as_f64().unwrap(), 0.0051, "PSNR");
            shows(
                &row[6],
                p["spot_psnr"].as_f64().unwrap(),
                0.0051,
                "spot PSNR",
            );
            let front = match (p["pareto_bytes"] == true, p["pareto_seconds"] == true) {
                (true, true) => "bytes, seconds",
                (true, false) => "bytes",
                (false, true) => "seconds",
                _ => "",
            };
            assert_eq!(row[9], front);
        }
    };
    let quantized = json["quantized_points"].as_array().unwrap().len();
    assert!(quantized > 0, "the default sweep quantizes its front");
    check_report(&sweep.join("report.html"), 5 + 3 * 2 * front, |html| {
        check_points(html, "points", &json["points"]);
        check_points(html, "quantized", &json["quantized_points"]);
    });
    assert!(
        json["files"]
            .as_array()
            .unwrap()
            .contains(&Value::from(s(&sweep.join("report.html"))))
    );
    let methods = tmp.path().join("methods");
    ok(&run(&[
        "compare-methods",
        &data,
        "-T",
        "2,4",
        "-P",
        "2",
        "--ranks",
        "1,2,4",
        "--repeats",
        "1",
        "-o",
        &s(&methods),
        "-q",
    ]));
    let json = read_json(&methods.join("compare.json"));
    // one chart; the renders of each method (tucker, quantized, peers, nmf)
    let names = json["methods"].as_array().unwrap().len();
    check_report(&methods.join("report.html"), 1 + 3 * names, |html| {
        let rows = table(html, "points");
        let points = json["points"].as_array().unwrap();
        assert_eq!(rows.len(), points.len());
        for (row, p) in rows.iter().zip(points) {
            assert_eq!(row[0], p["method"].as_str().unwrap());
            assert_eq!(row[1], p["label"].as_str().unwrap());
            assert_eq!(row[2], p["bytes"].to_string());
            let rmse = p["rmse"].as_f64().unwrap();
            shows(&row[3], rmse, 5e-4 * rmse, "RMSE");
            shows(
                &row[5],
                p["spot_psnr"].as_f64().unwrap(),
                0.0051,
                "spot PSNR",
            );
        }
        // the matched-size table: an RMSE per method at each size
        for (row, m) in table(html, "rmse_at_size")
            .iter()
            .zip(json["rmse_at_size"].as_array().unwrap())
        {
            shows(&row[0], m["at"].as_f64().unwrap(), 0.51, "matched size");
            for (cell, v) in row[1..].iter().zip(m["methods"].as_array().unwrap()) {
                match v["rmse"].as_f64() {
                    Some(x) => shows(cell, x, 5e-4 * x, "matched RMSE"),
                    None => assert_eq!(cell, "–"),
                }
            }
        }
    });
}

/// The size of a PNG file.
fn png_size(path: &Path) -> (u32, u32) {
    common::read_png(path).2
}

#[test]
fn pngs_are_enlarged_compared_renders_share_a_white_point_and_reports_open() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |name: &str| s(&tmp.path().join(name));
    common::cli::simulate("chessboard4", &p("c.npy"), 24, 9);
    common::cli::example_scene(&tmp.path().join("spot.toml"));
    ok(&run(&[
        "compress",
        &p("c.npy"),
        "-o",
        &p("c.sssf"),
        "-T",
        "3",
        "-P",
        "2",
        "-q",
    ]));
    // the default: the least whole factor giving 512 px or more (24 -> 22)
    let scene = p("spot.toml");
    let render = |material: &str, out: &str, extra: &[&str]| {
        let mut args = vec![
            "render",
            &scene,
            "--material",
            material,
            "-o",
            out,
            "--json",
            "-q",
        ];
        args.extend_from_slice(extra);
        ok(&run(&args))
    };
    let png_ref = p("ref.png");
    let summary = render(&p("c.npy"), &p("ref.exr"), &["--png", &png_ref]);
    assert_eq!(summary["png_scale"], 22);
    assert_eq!(png_size(Path::new(&png_ref)), (24 * 22, 24 * 22));
    render(
        &p("c.npy"),
        &p("ref3.exr"),
        &["--png", &p("ref3.png"), "--png-scale", "3"],
    );
    assert_eq!(png_size(&tmp.path().join("ref3.png")), (72, 72));
    for bad in ["0", "65", "2.5"] {
        usage_error(
            &run(&[
                "render",
                &p("spot.toml"),
                "--material",
                &p("c.npy"),
                "-o",
                &p("x.exr"),
                "--png",
                &p("x.png"),
                "--png-scale",
                bad,
            ]),
            "--png-scale",
        );
    }
    let report = p("render.html");
    let summary = render(&p("c.sssf"), &p("test.exr"), &["--report", &report]);
    assert_eq!(summary["report"], report.as_str());
    check_report(Path::new(&report), 1, |html| {
        assert!(html.contains("light points lit"));
    });
    // compare: the difference map is the renders' size (plus the colour bar
    // strip beside it); both PNGs share the reference's white point, so a
    // test image at half the reference's radiance never reaches full white
    let half = tmp.path().join("half.exr");
    {
        let img =
            sssfactor::render::image::FloatImage::read_exr(&tmp.path().join("ref.exr")).unwrap();
        let mut dim = img.clone();
        dim.pixels.iter_mut().for_each(|v| *v *= 0.5);
        dim.write_exr(&half, false).unwrap();
    }
    let report = p("compare.html");
    let summary = ok(&run(&[
        "compare",
        &p("ref.exr"),
        &s(&half),
        "--diff",
        &p("diff.png"),
        "--png",
        &p("a.png"),
        &p("b.png"),
        "--report",
        &report,
        "--json",
    ]));
    assert_eq!(summary["png_scale"], 22);
    let (dw, dh) = png_size(&tmp.path().join("diff.png"));
    assert_eq!(dh, 24 * 22);
    assert!(dw > 24 * 22 && dw < 24 * 22 + 400, "{dw}");
    let brightest = |name: &str| {
        let (px, c) = decode_png(&tmp.path().join(name));
        px.chunks_exact(c)
            .map(|p| p[0].max(p[1]).max(p[2]))
            .max()
            .unwrap()
    };
    assert_eq!(brightest("a.png"), 255, "the reference reaches its white");
    // half the radiance under the sRGB curve: about 186 of 255
    let b = brightest("b.png");
    assert!(
        (180..=192).contains(&b),
        "the test image's brightest is {b}"
    );
    check_report(Path::new(&report), 3, |html| {
        let psnr = summary["psnr"].as_f64().unwrap();
        assert!(
            html.contains(&format!("{psnr:.2} dB")),
            "the PSNR is on the page"
        );
    });
    // a report is an HTML output: another extension is a usage error
    usage_error(
        &run(&["compare", &p("ref.exr"), &s(&half), "--report", &p("r.png")]),
        "name it",
    );
}

#[test]
fn compress_reports_say_what_was_chosen_and_show_the_render() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |name: &str| s(&tmp.path().join(name));
    common::cli::simulate("chessboard4", &p("c.npy"), 24, 9);
    // a target run: the page holds its summary, which says why
    let report = p("target.html");
    let out = run(&[
        "compress",
        &p("c.npy"),
        "-o",
        &p("t.sssf"),
        "--target-rmse",
        "2e-3",
        "--report",
        &report,
        "-q",
    ]);
    let text = String::from_utf8_lossy(&ok_text(&out)).into_owned();
    assert!(
        text.contains("why: the smallest file meeting the target"),
        "{text}"
    );
    check_report(Path::new(&report), 3, |html| {
        let first = text.lines().next().unwrap();
        assert!(html.contains(first), "the summary is on the page: {first}");
    });
    // a plain compression and a baseline write one too
    for (name, extra) in [
        ("plain", &["-T", "3"][..]),
        ("nmf", &["--method", "nmf", "-T", "2"][..]),
    ] {
        let report = p(&format!("{name}.html"));
        let data = p("c.npy");
        let mut args = vec!["compress", &data];
        let output = p(&format!("{name}.sssf"));
        args.extend(["-o", &output, "--report", &report, "-q"]);
        args.extend_from_slice(extra);
        ok(&run(&args));
        check_report(Path::new(&report), 3, |html| {
            assert!(html.contains("render PSNR"));
        });
    }
    // inspect describes a baseline's quantization in its own terms
    let shown = run(&["inspect", &p("nmf.sssf")]);
    let shown = String::from_utf8_lossy(&ok_text(&shown)).into_owned();
    assert!(
        shown.contains("steps: w ") && !shown.contains("beta") && !shown.contains("Tucker"),
        "{shown}"
    );
    // the report is an output like any: it exists, so it is refused
    let again = run(&[
        "compress",
        &p("c.npy"),
        "-o",
        &p("other.sssf"),
        "--report",
        &report,
        "-q",
    ]);
    common::cli::refused(&again, "target.html");
    assert!(
        !tmp.path().join("other.sssf").exists(),
        "refused before any work"
    );
}

/// Asserts success; stdout.
fn ok_text(out: &std::process::Output) -> Vec<u8> {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout.clone()
}
