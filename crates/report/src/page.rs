//! The HTML page: inline CSS, every figure's SVG inline (so the page alone is the report:
//! no script, no font, no request), tables as HTML.

use std::fmt::Write as _;

use crate::bev::escape;
use crate::stats::ComparisonRow;

/// One figure of a section.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File stem (`plots/<key>.svg`) and element id.
    pub key: String,
    /// The SVG document.
    pub svg: String,
    /// Caption (plain text).
    pub caption: String,
}

/// One section: a heading, an explanation, figures, and any HTML tables.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Section {
    /// Element id.
    pub id: String,
    /// Heading.
    pub title: String,
    /// Paragraphs above the figures (plain text).
    pub intro: Vec<String>,
    /// Raw HTML placed before the figures (tables built here).
    pub html: String,
    /// Figures.
    pub figures: Vec<Figure>,
}

const CSS: &str = "body{font-family:sans-serif;margin:24px auto;max-width:1240px;color:#222;line-height:1.4}\
h1{font-size:24px;margin-bottom:4px}h2{font-size:19px;border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:34px}\
p.note{color:#555;margin-top:0}table{border-collapse:collapse;margin:10px 0;font-size:13px}\
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}\
.figs{display:flex;flex-wrap:wrap;gap:14px}figure{margin:0;border:1px solid #ddd;padding:6px;background:#fff}\
figcaption{font-size:12px;color:#555;max-width:560px}nav a{margin-right:14px}\
table.views td{vertical-align:top;padding:4px}table.views figure{border:none;padding:0}\
.legend span{display:inline-block;margin-right:16px;font-size:12px}.swatch{display:inline-block;width:14px;height:10px;margin-right:4px;vertical-align:middle;border:1px solid #555}";

/// The whole page.
pub fn html(title: &str, notes: &[String], sections: &[Section]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{CSS}</style></head><body>\n<h1>{}</h1>\n",
        escape(title),
        escape(title)
    );
    for n in notes {
        let _ = writeln!(s, "<p class=\"note\">{}</p>", escape(n));
    }
    s.push_str("<nav>");
    for sec in sections {
        let _ = write!(s, "<a href=\"#{}\">{}</a>", sec.id, escape(&sec.title));
    }
    s.push_str("</nav>\n");
    for sec in sections {
        let _ = writeln!(s, "<section id=\"{}\"><h2>{}</h2>", sec.id, escape(&sec.title));
        for p in &sec.intro {
            let _ = writeln!(s, "<p>{}</p>", escape(p));
        }
        s.push_str(&sec.html);
        if !sec.figures.is_empty() {
            s.push_str("<div class=\"figs\">\n");
            for f in &sec.figures {
                let _ = writeln!(
                    s,
                    "<figure class=\"plot\" id=\"plot-{}\">{}<figcaption>{}</figcaption></figure>",
                    f.key,
                    f.svg,
                    escape(&f.caption)
                );
            }
            s.push_str("</div>\n");
        }
        s.push_str("</section>\n");
    }
    s.push_str("</body></html>\n");
    s
}

/// An HTML table: `header` cells and rows of already formatted cells (escaped here).
pub fn table(class: &str, header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = format!("<table class=\"{class}\"><tr>");
    for h in header {
        let _ = write!(s, "<th>{}</th>", escape(h));
    }
    s.push_str("</tr>");
    for r in rows {
        s.push_str("<tr>");
        for c in r {
            let _ = write!(s, "<td>{}</td>", escape(c));
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>\n");
    s
}

/// The comparison table `tessera demo` prints, as HTML.
pub fn comparison_table(rows: &[ComparisonRow]) -> String {
    let header = [
        "strategy",
        "actors",
        "scenes",
        "regions",
        "cost",
        "overshoot",
        "moving %",
        "moving/cost",
        "turning/cost",
        "H_P/cost (distinct)",
        "H_P/cost (per region)",
    ];
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.strategy.clone(),
                r.actors.to_string(),
                r.scenes.to_string(),
                r.regions.to_string(),
                format!("{:.0}", r.cost),
                format!("{:.0}", r.overshoot),
                format!("{:.1}%", 100.0 * r.moving_share),
                format!("{:.3}", r.moving_per_cost),
                format!("{:.3}", r.turning_per_cost),
                format!("{:.3}", r.entropy_per_cost),
                format!("{:.3}", r.region_entropy_per_cost),
            ]
        })
        .collect();
    table("comparison", &header, &body)
}
