//! The results: one Parquet row per trained model (`results.parquet`, flat columns), and a
//! Markdown page with the paper's Table 1 layout (meanADE by action at the last iteration,
//! mean ± standard deviation over seeds), the learning curves and the density table.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use tessera_core::Action;

use crate::ExperimentError;
use crate::config::{ExperimentConfig, Method};
use crate::run::ResultRow;

/// A named `f64` column and how to read it from a row.
type Column = (String, Box<dyn Fn(&ResultRow) -> f64>);

/// Writes `rows` as one Parquet file at `path`.
pub fn write_parquet(rows: &[ResultRow], path: &Path) -> Result<(), ExperimentError> {
    let mut fields = vec![
        Field::new("experiment", DataType::Utf8, false),
        Field::new("method", DataType::Utf8, false),
        Field::new("density", DataType::Float64, false),
        Field::new("seed", DataType::UInt64, false),
        Field::new("iteration", DataType::UInt32, false),
    ];
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.experiment))),
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.method))),
        Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.density))),
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.seed))),
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.iteration))),
    ];
    let mut u64s = |name: String, f: &dyn Fn(&ResultRow) -> u64| {
        fields.push(Field::new(name, DataType::UInt64, false));
        cols.push(Arc::new(UInt64Array::from_iter_values(rows.iter().map(f))));
    };
    u64s("labeled_actors".into(), &|r| r.labeled_actors);
    u64s("labeled_moving".into(), &|r| r.labeled_moving);
    u64s("labeled_scenes".into(), &|r| r.labeled_scenes);
    u64s("labeled_regions".into(), &|r| r.labeled_regions);
    u64s("test_actors".into(), &|r| r.eval.overall.actors);
    let mut f64s: Vec<Column> = vec![
        ("cost".into(), Box::new(|r| r.cost)),
        ("min_ade".into(), Box::new(|r| r.eval.overall.min_ade)),
        ("mean_ade".into(), Box::new(|r| r.eval.overall.mean_ade)),
        ("moving_min_ade".into(), Box::new(|r| r.eval.moving.min_ade)),
        ("moving_mean_ade".into(), Box::new(|r| r.eval.moving.mean_ade)),
        ("train_seconds".into(), Box::new(|r| r.train_seconds)),
        ("actor_epochs_per_second".into(), Box::new(|r| r.actor_epochs_per_second)),
        ("score_seconds".into(), Box::new(|r| r.score_seconds)),
    ];
    for (i, &a) in Action::ALL.iter().enumerate() {
        f64s.push((format!("{a}_min_ade"), Box::new(move |r| r.eval.by_action[i].1.min_ade)));
        f64s.push((format!("{a}_mean_ade"), Box::new(move |r| r.eval.by_action[i].1.mean_ade)));
        f64s.push((format!("{a}_actors"), Box::new(move |r| r.eval.by_action[i].1.actors as f64)));
    }
    for (name, f) in f64s {
        fields.push(Field::new(name, DataType::Float64, false));
        cols.push(Arc::new(Float64Array::from_iter_values(rows.iter().map(f))));
    }
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), cols)?;
    let io = |e| ExperimentError::Io { path: path.to_owned(), source: e };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = parquet::arrow::ArrowWriter::try_new(file, batch.schema(), None)?;
    w.write(&batch)?;
    w.close()?;
    Ok(())
}

/// Mean and sample standard deviation.
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 { xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, var.sqrt())
}

fn pm(xs: &[f64]) -> String {
    let (m, s) = mean_sd(xs);
    format!("{m:.3} ± {s:.3}")
}

/// The Markdown page; `header` is prepended verbatim (command, commit, timings).
pub fn markdown(config: &ExperimentConfig, rows: &[ResultRow], header: &str) -> String {
    let mut md = String::new();
    md.push_str(header);
    let last = config.iterations;
    let active = |m: Method, it: u32| -> Vec<&ResultRow> {
        rows.iter().filter(|r| r.experiment == "active" && r.method == m.key() && r.iteration == it).collect()
    };
    let _ = writeln!(
        md,
        "\n## Table 1 layout: meanADE (m) by high-level action at iteration {last}\n\n\
         Mean ± standard deviation over {} seeds; test set of {} fully labeled scenes (detected actors).\n",
        config.seeds.len(),
        config.test_scenes
    );
    md.push_str("| Selection | Straight | Left | Right | U-turn | Stationary | moving | all | minADE moving | labeled actors |\n");
    md.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for &m in &config.methods {
        let rs = active(m, last);
        if rs.is_empty() {
            continue;
        }
        let act =
            |a: Action| pm(&rs.iter().map(|r| r.eval.by_action[a.index()].1.mean_ade).collect::<Vec<_>>());
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} |",
            m.name(),
            act(Action::Straight),
            act(Action::Left),
            act(Action::Right),
            act(Action::UTurn),
            act(Action::Stationary),
            pm(&rs.iter().map(|r| r.eval.moving.mean_ade).collect::<Vec<_>>()),
            pm(&rs.iter().map(|r| r.eval.overall.mean_ade).collect::<Vec<_>>()),
            pm(&rs.iter().map(|r| r.eval.moving.min_ade).collect::<Vec<_>>()),
            mean_sd(&rs.iter().map(|r| r.labeled_actors as f64).collect::<Vec<_>>()).0,
        );
    }
    if let Some(r) = rows.iter().find(|r| r.experiment == "active") {
        let counts: Vec<String> = r.eval.by_action.iter().map(|(a, s)| format!("{a} {}", s.actors)).collect();
        let _ = writeln!(md, "\nTest actors per action: {}.", counts.join(", "));
    }
    md.push_str("\n## Learning curves: meanADE of moving actors vs labeled actors\n\n");
    md.push_str("| Selection | iteration | labeled actors | moving share of labels | scenes | meanADE moving | minADE moving |\n");
    md.push_str("|---|---|---|---|---|---|---|\n");
    for &m in &config.methods {
        for it in 0..=last {
            let rs = active(m, it);
            if rs.is_empty() {
                continue;
            }
            let f = |g: &dyn Fn(&ResultRow) -> f64| rs.iter().map(|r| g(r)).collect::<Vec<_>>();
            let _ = writeln!(
                md,
                "| {} | {it} | {:.0} | {:.3} | {:.0} | {} | {} |",
                m.name(),
                mean_sd(&f(&|r| r.labeled_actors as f64)).0,
                mean_sd(&f(&|r| r.labeled_moving as f64 / r.labeled_actors.max(1) as f64)).0,
                mean_sd(&f(&|r| r.labeled_scenes as f64)).0,
                pm(&f(&|r| r.eval.moving.mean_ade)),
                pm(&f(&|r| r.eval.moving.min_ade)),
            );
        }
    }
    let mut by_r: BTreeMap<u64, Vec<&ResultRow>> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.experiment == "density") {
        by_r.entry((r.density * 1e6).round() as u64).or_default().push(r);
    }
    if !by_r.is_empty() {
        let _ = writeln!(
            md,
            "\n## Partial labeling (§4.1): random regions at density r, total budget {:.0}\n",
            config.total_budget()
        );
        md.push_str("| r | labeled actors | scenes | meanADE moving | minADE moving | meanADE all | Straight | Left | Right | Stationary |\n");
        md.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
        for rs in by_r.values().rev() {
            let f = |g: &dyn Fn(&ResultRow) -> f64| rs.iter().map(|r| g(r)).collect::<Vec<_>>();
            let act = |a: Action| pm(&f(&|r| r.eval.by_action[a.index()].1.mean_ade));
            let _ = writeln!(
                md,
                "| {:.3} | {:.0} | {:.0} | {} | {} | {} | {} | {} | {} | {} |",
                rs[0].density,
                mean_sd(&f(&|r| r.labeled_actors as f64)).0,
                mean_sd(&f(&|r| r.labeled_scenes as f64)).0,
                pm(&f(&|r| r.eval.moving.mean_ade)),
                pm(&f(&|r| r.eval.moving.min_ade)),
                pm(&f(&|r| r.eval.overall.mean_ade)),
                act(Action::Straight),
                act(Action::Left),
                act(Action::Right),
                act(Action::Stationary),
            );
        }
    }
    let thr: Vec<f64> = rows.iter().map(|r| r.actor_epochs_per_second).collect();
    let secs: f64 = rows.iter().map(|r| r.train_seconds).sum();
    let score: f64 = rows.iter().map(|r| r.score_seconds).sum();
    let _ = writeln!(
        md,
        "\n## Cost of the run\n\n{} trainings, {secs:.0} s training in all; training throughput {} labeled actors × epochs per second (mean ± sd over trainings); {score:.0} s re-scoring pools.",
        rows.len(),
        pm(&thr)
    );
    md
}

#[cfg(test)]
mod tests {
    use super::mean_sd;

    #[test]
    fn mean_and_sample_sd() {
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((s - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_sd(&[7.0]), (7.0, 0.0));
    }
}
