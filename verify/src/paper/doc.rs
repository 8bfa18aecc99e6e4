//! The report writer: Markdown and self-contained HTML produced side by side from the
//! same calls, so the two never disagree.

use std::path::Path;

use super::Result;

/// Markdown and HTML written side by side from the same calls.
pub struct Doc {
    pub md: String,
    pub html: String,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

impl Doc {
    pub fn new(title: &str) -> Doc {
        Doc {
            md: format!("# {title}\n\n"),
            html: format!(
                "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/><title>{}</title><style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;line-height:1.45}}table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:4px 8px;vertical-align:top}}th{{background:#eee}}.v-reproduced{{background:#e3f6e3}}.v-not{{background:#fbe3e3}}.v-reading{{background:#fff5d6}}code{{background:#f3f3f3}}</style></head><body>\n<h1>{}</h1>\n",
                esc(title),
                esc(title)
            ),
        }
    }
    pub fn h(&mut self, level: usize, text: &str, anchor: &str) {
        self.md
            .push_str(&format!("{} {text}\n\n", "#".repeat(level)));
        self.html.push_str(&format!(
            "<h{level} id=\"{anchor}\">{}</h{level}>\n",
            esc(text)
        ));
    }
    pub fn p(&mut self, text: &str) {
        self.md.push_str(text);
        self.md.push_str("\n\n");
        self.html.push_str(&format!("<p>{}</p>\n", esc(text)));
    }
    pub fn list(&mut self, items: &[String]) {
        self.html.push_str("<ul>\n");
        for i in items {
            self.md.push_str(&format!("- {i}\n"));
            self.html.push_str(&format!("<li>{}</li>\n", esc(i)));
        }
        self.md.push('\n');
        self.html.push_str("</ul>\n");
    }
    pub fn table(&mut self, head: &[&str], rows: &[Vec<String>], verdict_col: Option<usize>) {
        self.md.push_str(&format!(
            "| {} |\n|{}\n",
            head.join(" | "),
            "---|".repeat(head.len())
        ));
        self.html.push_str("<table><tr>");
        for h in head {
            self.html.push_str(&format!("<th>{}</th>", esc(h)));
        }
        self.html.push_str("</tr>\n");
        for r in rows {
            self.md.push_str(&format!(
                "| {} |\n",
                r.iter().map(|c| md_cell(c)).collect::<Vec<_>>().join(" | ")
            ));
            self.html.push_str("<tr>");
            for (k, c) in r.iter().enumerate() {
                let class = match verdict_col {
                    Some(v) if v == k && c.starts_with("reproduced only") => " class=\"v-reading\"",
                    Some(v) if v == k && c.starts_with("reproduced") => " class=\"v-reproduced\"",
                    Some(v) if v == k && c.starts_with("not") => " class=\"v-not\"",
                    _ => "",
                };
                self.html.push_str(&format!("<td{class}>{}</td>", esc(c)));
            }
            self.html.push_str("</tr>\n");
        }
        self.md.push('\n');
        self.html.push_str("</table>\n");
    }
    pub fn figure(&mut self, out: &Path, file: &str, svg: &str, caption: &str) -> Result<()> {
        sim::output::write_atomic(&out.join("figures").join(file), svg.as_bytes())?;
        self.md
            .push_str(&format!("![{caption}](figures/{file})\n\n*{caption}*\n\n"));
        self.html.push_str(&format!(
            "<figure>{svg}<figcaption>{}</figcaption></figure>\n",
            esc(caption)
        ));
        Ok(())
    }
    pub fn raw_md(&mut self, md: &str) {
        self.md.push_str(md);
        self.md.push('\n');
        self.html.push_str(&format!("<pre>{}</pre>\n", esc(md)));
    }
}
