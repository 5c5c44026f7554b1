//! Tessera's **report** (`tessera report`): what each strategy bought, drawn so a person can
//! check a spending decision by looking — the paper's selection statistics and bird's-eye
//! views, the spend per iteration, the comparison table and an experiment's results.
//!
//! # Design
//!
//! * **A pure rendering core, I/O at the edges.** [`load`] reads the tables into plain data
//!   ([`ReportInput`]); [`stats`] computes the numbers; [`plot`], [`bev`] and [`page`] turn
//!   them into SVG and HTML strings; [`output`] publishes the files. Tests build the input by
//!   hand and check the numbers against independent counts.
//! * **One self-contained page.** `index.html` inlines its CSS and every figure's SVG: no
//!   script, no font, no network request; each figure is also a file (`plots/`, `views/`), and
//!   `report.json` holds every number drawn, for machines.
//! * **Plots by `plotters`' SVG backend, views by hand.** Charts are `plotters` bar and line
//!   charts; a bird's-eye view is geometry in metres, written as SVG elements through one
//!   projection ([`bev::Projection`]) and tested against the closed form.
//! * **Deterministic.** The same inputs give the same bytes (seeded sample scenes, fixed
//!   precision, no timestamps), so an identical rerun is detected and left alone.

pub mod bev;
pub mod figures;
pub mod hist;
pub mod input;
pub mod load;
pub mod output;
pub mod page;
pub mod plot;
pub mod stats;

use std::collections::BTreeMap;

pub use input::{DetectionRow, ExperimentRow, ReportInput, SceneInput, StrategyInput};
pub use load::{LoadError, Sources, SourcesError};
pub use output::{WriteError, Written, write_report};
pub use plot::PlotError;
pub use stats::{ComparisonRow, IterationStat, Pick, comparison};

/// What the page says about itself.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReportOptions {
    /// The page's title.
    pub title: String,
    /// Lines shown under the title (the inputs, "simulated data", …).
    pub notes: Vec<String>,
    /// The scenes the bird's-eye views show ([`stats::sample_scenes`]).
    pub views: Vec<(u64, Pick)>,
}

/// The rendered report: every file by its path relative to the output directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// `index.html`, `report.json`, `plots/*.svg`, `views/*.svg`.
    pub files: BTreeMap<String, Vec<u8>>,
    /// The comparison table's rows.
    pub comparison: Vec<ComparisonRow>,
}

/// Renders the report of `input`.
pub fn render(input: &ReportInput, opts: &ReportOptions) -> Result<Report, PlotError> {
    let hists = stats::selection_histograms(input);
    let comparison = stats::comparison(input);
    let its: Vec<(String, Vec<IterationStat>)> =
        comparison.iter().map(|r| (r.strategy.clone(), r.iterations.clone())).collect();
    let mut sections = Vec::new();
    if !input.strategies.is_empty() {
        sections.push(page::Section {
            id: "comparison".into(),
            title: "Comparison".into(),
            intro: vec![
                "What each strategy bought with its budget (the table `tessera demo` prints). H_P/cost (distinct) \
                 sums the prediction entropy of every detection touching a labeled region once; H_P/cost (per \
                 region) sums the labeled regions' scores, which counts a detection once per region it touches \
                 and so favours whole scenes."
                    .into(),
            ],
            html: page::comparison_table(&comparison),
            figures: vec![],
        });
        sections.push(figures::selection(&hists)?);
        sections.push(figures::per_iteration(input, &its)?);
    }
    let mut view_files = Vec::new();
    if !opts.views.is_empty() {
        let (views, files) = figures::views(input, &opts.views);
        sections.push(views);
        view_files = files;
    }
    if let Some(rows) = &input.experiment {
        sections.push(figures::experiment(rows)?);
    }
    let mut files = BTreeMap::new();
    for f in sections.iter().flat_map(|s| &s.figures) {
        files.insert(format!("plots/{}.svg", f.key), f.svg.clone().into_bytes());
    }
    for (name, svg) in view_files {
        files.insert(name, svg.into_bytes());
    }
    files.insert("index.html".into(), page::html(&opts.title, &opts.notes, &sections).into_bytes());
    let json = serde_json::json!({
        "comparison": comparison,
        "histograms": hists,
        "views": opts.views.iter().map(|(s, p)| serde_json::json!({"scene_id": s, "pick": p})).collect::<Vec<_>>(),
    });
    let mut json = serde_json::to_string_pretty(&json).unwrap_or_default();
    json.push('\n');
    files.insert("report.json".into(), json.into_bytes());
    Ok(Report { files, comparison })
}

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The inputs are missing, inconsistent or unreadable.
    #[error("reading the report's inputs: {0}")]
    Sources(#[from] SourcesError),
    /// A figure could not be drawn.
    #[error("drawing the report: {0}")]
    Plot(#[from] PlotError),
    /// The output directory could not be written.
    #[error("writing the report: {0}")]
    Write(#[from] WriteError),
}

/// Loads what `sources` names, renders it under `title` (with `notes` and a line per input
/// under it) and publishes it as the directory `out`.
pub fn generate(
    sources: &Sources,
    title: &str,
    mut notes: Vec<String>,
    out: &std::path::Path,
) -> Result<(Report, Written), ReportError> {
    let (input, views) = load::input(sources)?;
    notes.extend(describe(sources));
    let opts = ReportOptions { title: title.to_owned(), notes, views };
    let report = render(&input, &opts)?;
    let written = write_report(&report.files, out)?;
    Ok((report, written))
}

/// The inputs, as lines under the title.
fn describe(s: &Sources) -> Vec<String> {
    let list =
        |ps: &[std::path::PathBuf]| ps.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    let mut notes = Vec::new();
    if !s.data.is_empty() {
        notes.push(format!("dataset: {}; ledgers: {}", list(&s.data), list(&s.ledgers)));
    }
    if let Some(t) = &s.truth {
        notes.push(format!("ground truth: {}", t.display()));
    }
    if let Some(m) = &s.map {
        notes.push(format!("map: {}", m.display()));
    }
    if let Some(e) = &s.experiment {
        notes.push(format!("experiment: {}", e.display()));
    }
    notes
}
