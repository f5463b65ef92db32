//! HTML reports: one self-contained page per run, for a person to open in
//! a browser or send on. No scripts, no network, no external files: images
//! are inlined as `data:` URIs and the style sheet is in the page, so the
//! page alone shows everything (its folder holds the same figures as
//! files beside it).
//!
//! A [`Page`] is built in reading order (headings, paragraphs, tables,
//! figures) and written atomically like every output. Text is escaped;
//! numbers are formatted by the caller, from the same values the command
//! writes as JSON, so a table and its JSON agree.

pub mod results;

use std::fmt::Write as _;
use std::path::Path;

use base64::Engine as _;

use crate::error::Result;

/// An HTML page under construction.
#[derive(Clone, Debug)]
pub struct Page {
    title: String,
    body: String,
}

/// One image of a row of figures.
#[derive(Clone, Debug)]
pub struct Figure {
    /// PNG bytes.
    pub png: Vec<u8>,
    /// What the image shows, for the caption and the `alt` text.
    pub caption: String,
    /// The height (CSS pixels) to show it at, its width in proportion;
    /// `None` shows it at its own size (narrowed to fit the page).
    pub height: Option<u32>,
}

impl Page {
    /// A page titled `title` (the first heading too).
    pub fn new(title: &str) -> Self {
        let mut page = Page {
            title: title.to_string(),
            body: String::new(),
        };
        page.heading(1, title);
        page
    }

    /// A heading of `level` 1 to 3.
    pub fn heading(&mut self, level: u8, text: &str) -> &mut Self {
        let l = level.clamp(1, 3);
        let _ = writeln!(self.body, "<h{l}>{}</h{l}>", escape(text));
        self
    }

    /// A paragraph of plain text.
    pub fn paragraph(&mut self, text: &str) -> &mut Self {
        let _ = writeln!(self.body, "<p>{}</p>", escape(text));
        self
    }

    /// Preformatted text (a command line), as written.
    pub fn code(&mut self, text: &str) -> &mut Self {
        let _ = writeln!(self.body, "<pre>{}</pre>", escape(text));
        self
    }

    /// Name–value pairs, as a two-column table.
    pub fn facts(&mut self, pairs: &[(&str, String)]) -> &mut Self {
        self.body.push_str("<table class=\"facts\">\n");
        for (name, value) in pairs {
            let _ = writeln!(
                self.body,
                "<tr><th>{}</th><td>{}</td></tr>",
                escape(name),
                escape(value)
            );
        }
        self.body.push_str("</table>\n");
        self
    }

    /// A table with an `id` (for a reader to find it), a header row and
    /// rows of cells.
    pub fn table(&mut self, id: &str, header: &[&str], rows: &[Vec<String>]) -> &mut Self {
        let _ = writeln!(self.body, "<table class=\"data\" id=\"{}\">", escape(id));
        self.body.push_str("<thead><tr>");
        for h in header {
            let _ = write!(self.body, "<th>{}</th>", escape(h));
        }
        self.body.push_str("</tr></thead>\n<tbody>\n");
        for row in rows {
            self.body.push_str("<tr>");
            for cell in row {
                let _ = write!(self.body, "<td>{}</td>", escape(cell));
            }
            self.body.push_str("</tr>\n");
        }
        self.body.push_str("</tbody></table>\n");
        self
    }

    /// A row of figures side by side (wrapping on a narrow window).
    pub fn figures(&mut self, figures: &[Figure]) -> &mut Self {
        self.body.push_str("<div class=\"figures\">\n");
        for f in figures {
            let style = f
                .height
                .map_or(String::new(), |h| format!(" style=\"height: {h}px\""));
            let _ = writeln!(
                self.body,
                "<figure><img src=\"data:image/png;base64,{}\" alt=\"{}\"{style}>\
                 <figcaption>{}</figcaption></figure>",
                base64::engine::general_purpose::STANDARD.encode(&f.png),
                escape(&f.caption),
                escape(&f.caption)
            );
        }
        self.body.push_str("</div>\n");
        self
    }

    /// The whole document.
    pub fn html(&self) -> String {
        format!(
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
             <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
             <meta name=\"generator\" content=\"sssfactor {}\">\n\
             <title>{}</title>\n<style>\n{STYLE}</style>\n</head>\n<body>\n{}</body>\n</html>\n",
            env!("CARGO_PKG_VERSION"),
            escape(&self.title),
            self.body
        )
    }

    /// Writes the page to `path`, atomically.
    pub fn write(&self, path: &Path, overwrite: bool) -> Result<()> {
        crate::output::write_file_atomic(path, overwrite, self.html().as_bytes())
    }
}

/// The page's style: readable widths, tables with aligned numbers, images
/// drawn pixel for pixel (an enlarged render keeps its square points).
const STYLE: &str = "\
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 80em; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.3em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
pre { background: #f4f4f4; padding: 0.6em; overflow-x: auto; white-space: pre-wrap; }
table { border-collapse: collapse; margin: 0.6em 0; }
th, td { padding: 0.2em 0.7em; border-bottom: 1px solid #e4e4e4; }
table.data td { text-align: right; font-variant-numeric: tabular-nums; }
table.data th { background: #f4f4f4; }
table.facts th { text-align: left; font-weight: normal; color: #555; }
.figures { display: flex; flex-wrap: wrap; gap: 1em; align-items: flex-start; }
figure { margin: 0; display: table; }
figure img { max-width: 100%; width: auto; image-rendering: pixelated; }
figcaption { display: table-caption; caption-side: bottom; font-size: 0.9em; color: #444; }
";

/// `text` with the five HTML-special characters escaped.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_and_images_inlined() {
        let mut page = Page::new("a <b> & 'c'");
        page.paragraph("x < y")
            .table("t", &["a&b"], &[vec!["<1>".into()]])
            .figures(&[Figure {
                png: vec![0x89, b'P', b'N', b'G'],
                caption: "\"q\"".into(),
                height: Some(7),
            }]);
        let html = page.html();
        assert!(html.contains("<title>a &lt;b&gt; &amp; &#39;c&#39;</title>"));
        assert!(html.contains("<p>x &lt; y</p>"));
        assert!(html.contains("<th>a&amp;b</th>") && html.contains("<td>&lt;1&gt;</td>"));
        // the bytes, base64: 0x89 'P' 'N' 'G' -> iVBORw==
        assert!(html.contains("src=\"data:image/png;base64,iVBORw==\""));
        assert!(html.contains("alt=\"&quot;q&quot;\" style=\"height: 7px\""));
        assert!(!html.contains("<script"), "a report runs no scripts");
    }
}
