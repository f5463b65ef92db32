//! Every link in the documentation resolves inside the repository: the
//! Markdown links of README.md, python/README.md and docs/*.md (relative
//! to the file), and the repository paths they name in backticks
//! (`docs/format.md`, `tools/guarantees.py`, `lib/src/report/`), so a
//! fresh clone's reader never follows a link to nothing, nor out of the
//! repository.

use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The Markdown files a reader opens.
fn documents() -> Vec<PathBuf> {
    let root = Path::new(ROOT);
    let mut files = vec![root.join("README.md"), root.join("python/README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    files
}

/// The targets of `[text](target)` links in `text`.
fn links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        if let Some(end) = rest.find(')') {
            let target = &rest[..end];
            if !target.contains(char::is_whitespace) {
                out.push(target.to_string());
            }
        }
    }
    out
}

/// The repository paths named in backticks: a top-level folder of the
/// repository, then path characters only.
fn named_paths(text: &str) -> Vec<String> {
    const TOP: [&str; 9] = [
        "docs/", "tools/", "tests/", "lib/", "src/", "benches/", "python/", "fuzz/", ".ci/",
    ];
    let path_char = |c: char| c.is_ascii_alphanumeric() || "_./-".contains(c);
    text.split('`')
        .skip(1)
        .step_by(2)
        .filter(|s| TOP.iter().any(|t| s.starts_with(t)))
        .filter(|s| s.chars().all(path_char) && !s.contains("..."))
        .map(String::from)
        .collect()
}

#[test]
fn every_link_in_the_documentation_resolves_inside_the_repository() {
    let root = Path::new(ROOT).canonicalize().unwrap();
    let mut broken = Vec::new();
    let mut checked = 0;
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).unwrap();
        let name = doc
            .strip_prefix(&root)
            .unwrap_or(&doc)
            .display()
            .to_string();
        for target in links(&text) {
            if target.starts_with("http://")
                || target.starts_with("https://")
                || target.starts_with("mailto:")
                || target.starts_with('#')
            {
                continue;
            }
            checked += 1;
            let file = target.split('#').next().unwrap();
            let path = doc.parent().unwrap().join(file);
            match path.canonicalize() {
                Ok(p) if p.starts_with(&root) => {}
                Ok(p) => broken.push(format!(
                    "{name}: ({target}) leaves the repository: {}",
                    p.display()
                )),
                Err(_) => broken.push(format!("{name}: ({target}) does not exist")),
            }
        }
        for named in named_paths(&text) {
            checked += 1;
            if !root.join(named.trim_end_matches('/')).exists() {
                broken.push(format!("{name}: `{named}` does not exist"));
            }
        }
        if text.contains("../shared/") {
            broken.push(format!("{name}: names ../shared/, outside the repository"));
        }
    }
    assert!(
        checked > 100,
        "only {checked} links found: is the parser right?"
    );
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_link_parser_finds_links_and_paths() {
    let text = "see [format](format.md#sections) and `docs/cli.md`, not `x/y` or \
                `tools/a.py --flag`; [site](https://example.com)";
    assert_eq!(links(text), ["format.md#sections", "https://example.com"]);
    assert_eq!(named_paths(text), ["docs/cli.md"]);
}
