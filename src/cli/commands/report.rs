//! What every run's HTML report shares (the page itself is
//! [`sssfactor::report`]): the command line that made it, the dataset, the
//! charts, and renders side by side with their difference maps.

use std::path::Path;

use sssfactor::dataset::Shape;
use sssfactor::error::Result;
use sssfactor::render::measure;
use sssfactor::report::Page;
pub(super) use sssfactor::report::results::{
    DIFF_AMPLIFICATION, Shown, chart, dataset_facts, renders,
};

/// A page titled `title`, opening with `what` the run did and the command
/// line that ran it.
pub(super) fn page(title: &str, what: &str) -> Page {
    let mut page = Page::new(title);
    page.paragraph(what);
    page.code(&command_line());
    page
}

/// The command line as a shell would take it back: arguments quoted where
/// they hold anything but plain characters.
pub(super) fn command_line() -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c);
    let args: Vec<String> = std::env::args_os()
        .enumerate()
        .map(|(i, a)| {
            let a = a.to_string_lossy().into_owned();
            let a = if i == 0 {
                Path::new(&a)
                    .file_name()
                    .map_or(a.clone(), |n| n.to_string_lossy().into_owned())
            } else {
                a
            };
            if !a.is_empty() && a.chars().all(plain) {
                a
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect();
    args.join(" ")
}

/// `compress --report`: the summary as printed, and the file's render
/// (`shown`) beside the data's (`reference`).
pub(super) fn compressed(
    title: &str,
    summary: &dyn std::fmt::Display,
    input: &Path,
    shape: Shape,
    reference: &measure::Reference,
    shown: Shown,
) -> Result<Page> {
    let mut page = page(
        title,
        "A dataset compressed into a factored file, measured against the data and rendered.",
    );
    page.heading(2, "Dataset")
        .facts(&dataset_facts(input, shape));
    page.heading(2, "Summary").code(&summary.to_string());
    renders(&mut page, "spot", reference.image(), &[shown])?;
    Ok(page)
}
