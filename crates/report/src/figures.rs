//! Each section of the report, from the numbers of [`crate::stats`] to figures.

use std::collections::{BTreeMap, BTreeSet};

use crate::bev::{self, BevActor, BevDetection, BevScene, BevStyle};
use crate::hist::Histogram;
use crate::input::{ExperimentRow, ReportInput};
use crate::page::{Figure, Section, table};
use crate::plot::{Bars, Lines, PlotError, bars_svg, lines_svg};
use crate::stats::{IterationStat, Pick, class_names};
use tessera_store::LabelRow;

/// The selection-statistics figure: one bar chart per histogram, strategies side by side.
pub fn selection(hists: &[Histogram]) -> Result<Section, PlotError> {
    let figures = hists
        .iter()
        .map(|h| {
            let bars = Bars {
                title: format!("labeled actors by {} per unit of cost", h.title),
                x_label: h.title.clone(),
                y_label: "distinct actors / cost unit".into(),
                groups: h.bins.clone(),
                series: h.series.iter().map(|s| s.strategy.clone()).collect(),
                values: h.series.iter().map(|s| s.per_cost.clone()).collect(),
                stacked: false,
                limits: vec![],
                limited: None,
                colours: vec![],
            };
            let counts: Vec<String> = h
                .series
                .iter()
                .map(|s| format!("{} {} actors for {:.0}", s.strategy, s.counts.iter().sum::<u64>(), s.cost))
                .collect();
            Ok(Figure { key: format!("hist-{}", h.key), svg: bars_svg(&bars)?, caption: counts.join("; ") })
        })
        .collect::<Result<_, PlotError>>()?;
    Ok(Section {
        id: "selection".into(),
        title: "Selection statistics".into(),
        intro: vec![
            "What each strategy bought: its labeled actors (each distinct actor once, however many of its \
             regions returned it) binned by high-level action, speed, distance to the SDV, LiDAR points and \
             class. Each bar is a count divided by the strategy's total true cost, so strategies that spent \
             different amounts compare: a taller bar means more such actors per unit spent."
                .into(),
        ],
        figures,
        ..Section::default()
    })
}

/// The per-iteration figures: spend against the budget, scenes touched, actors by class.
pub fn per_iteration(
    input: &ReportInput,
    its: &[(String, Vec<IterationStat>)],
) -> Result<Section, PlotError> {
    let groups: Vec<String> =
        its.iter().flat_map(|(s, v)| v.iter().map(move |i| format!("{s} {}", i.iteration))).collect();
    let all: Vec<&IterationStat> = its.iter().flat_map(|(_, v)| v).collect();
    // Series colours follow the strategy order for one-series charts (one colour per group is
    // not possible in a grouped chart; the group label names the strategy instead).
    let spend = Bars {
        title: "estimated vs true spend per iteration".into(),
        x_label: "strategy, iteration".into(),
        y_label: "cost units".into(),
        groups: groups.clone(),
        series: vec!["estimated".into(), "true".into()],
        values: vec![all.iter().map(|i| i.estimated).collect(), all.iter().map(|i| i.cost).collect()],
        stacked: false,
        limits: all.iter().map(|i| i.budget).collect(),
        limited: Some(1),
        colours: vec![6, 0],
    };
    let scenes = Bars {
        title: "scenes touched per iteration".into(),
        x_label: "strategy, iteration".into(),
        y_label: "scenes".into(),
        groups: groups.clone(),
        series: vec!["scenes with a labeled region".into()],
        values: vec![all.iter().map(|i| i.scenes as f64).collect()],
        stacked: false,
        limits: vec![],
        limited: None,
        colours: vec![2],
    };
    let classes = class_names(input);
    let by_class = Bars {
        title: "actors first returned per iteration, by class".into(),
        x_label: "strategy, iteration".into(),
        y_label: "actors".into(),
        groups,
        values: (0..classes.len())
            .map(|c| all.iter().map(|i| i.actors_by_class.get(c).copied().unwrap_or(0) as f64).collect())
            .collect(),
        series: classes,
        stacked: true,
        limits: vec![],
        limited: None,
        colours: vec![],
    };
    let budgets_known = all.iter().all(|i| i.budget.is_some());
    let rows: Vec<Vec<String>> = its
        .iter()
        .flat_map(|(s, v)| {
            v.iter().map(move |i| {
                vec![
                    s.clone(),
                    i.iteration.to_string(),
                    i.batches.to_string(),
                    i.budget.map_or("unknown".into(), |b| format!("{b:.0}")),
                    format!("{:.0}", i.estimated),
                    format!("{:.0}", i.cost),
                    format!("{:.0}", i.overshoot),
                    i.scenes.to_string(),
                ]
            })
        })
        .collect();
    let header =
        ["strategy", "iteration", "batches", "budget", "estimated", "true cost", "overshoot", "scenes"];
    let mut intro = vec![
        "Per iteration of each strategy: what the model estimated the selection would cost, what it truly \
         cost once labels came back (the black line is the iteration's budget; a red bar top is an overshoot), \
         how many scenes it touched (region-level strategies spread over many scenes, scene-level ones over \
         few), and the actors each iteration bought, by class."
            .into(),
    ];
    if !budgets_known {
        intro.push(
            "Some budgets are unknown: no batch summaries were found beside the ledger (../batches).".into(),
        );
    }
    Ok(Section {
        id: "iterations".into(),
        title: "Per iteration".into(),
        intro,
        html: table("iterations", &header, &rows),
        figures: vec![
            Figure {
                key: "iter-spend".into(),
                svg: bars_svg(&spend)?,
                caption: "estimated (grey) and true (blue) cost".into(),
            },
            Figure {
                key: "iter-scenes".into(),
                svg: bars_svg(&scenes)?,
                caption: "the sparsity effect".into(),
            },
            Figure {
                key: "iter-classes".into(),
                svg: bars_svg(&by_class)?,
                caption: "new actors by class".into(),
            },
        ],
    })
}

/// One view per (sample scene, strategy): the files' names and SVGs, and the section.
pub fn views(input: &ReportInput, picks: &[(u64, Pick)]) -> (Section, Vec<(String, String)>) {
    let style = BevStyle { width_px: 270.0, ..BevStyle::default() };
    let mut files = Vec::new();
    let mut rows = String::new();
    for &(scene_id, ref pick) in picks {
        let Some(scene) = input.scenes.get(&scene_id) else { continue };
        let truth = input.truth.as_ref().and_then(|t| t.get(&scene_id));
        let why = match pick {
            Pick::Valuable(s) => format!("{}'s most valuable", bev::escape(s)),
            Pick::Random => "random".to_owned(),
        };
        rows.push_str(&format!("<tr><th>scene {scene_id}<br>({why})</th>"));
        for s in &input.strategies {
            let returned: BTreeSet<u64> =
                s.labels.iter().filter(|r| r.scene_id == scene_id).map(|r| r.track_id).collect();
            let actor = |r: &LabelRow| BevActor {
                track_id: r.track_id,
                class: input.classes.name(r.class).into(),
                bbox: r.bbox,
                returned: returned.contains(&r.track_id),
                lidar_points: r.lidar_points,
            };
            let actors: Vec<BevActor> = match truth {
                Some(rows) => rows.iter().map(actor).collect(),
                None => {
                    let mut by_track = BTreeMap::new();
                    for r in
                        input.strategies.iter().flat_map(|s| &s.labels).filter(|r| r.scene_id == scene_id)
                    {
                        by_track.entry(r.track_id).or_insert(r);
                    }
                    by_track.values().map(|r| actor(r)).collect()
                }
            };
            let selected: Vec<_> =
                s.entries.iter().filter(|e| e.scene_id == scene_id).map(|e| e.region).collect();
            let bev = BevScene {
                title: format!("{}: {} regions, {} returned", s.name, selected.len(), returned.len()),
                grid: scene.grid,
                region_scores: scene.scores.clone(),
                selected,
                actors,
                detections: scene
                    .detections
                    .iter()
                    .map(|d| BevDetection { class: d.class.clone(), bbox: d.bbox, score: d.score })
                    .collect(),
                sdv: Some([0.0, 0.0]),
                map: input.maps.as_ref().and_then(|m| m.get(scene_id)).map(<[_]>::to_vec).unwrap_or_default(),
            };
            let svg = bev::render_svg(&bev, &style);
            let name = format!("views/scene-{scene_id}-{}.svg", s.name);
            rows.push_str(&format!(
                "<td><figure class=\"plot view\" id=\"view-{scene_id}-{}\">{svg}</figure></td>",
                s.name
            ));
            files.push((name, svg));
        }
        rows.push_str("</tr>\n");
    }
    let legend = "<p class=\"legend\">\
        <span><span class=\"swatch\" style=\"background:#fdae61\"></span>region score (heat map, darker = higher)</span>\
        <span><span class=\"swatch\" style=\"background:#3b6fd4;opacity:.5\"></span>selected region</span>\
        <span><span class=\"swatch\" style=\"background:#1f77b4;border:2px solid #000\"></span>actor returned by the batch</span>\
        <span><span class=\"swatch\" style=\"background:#1f77b4;opacity:.3\"></span>other ground-truth actor (blue vehicle, red pedestrian, green cyclist)</span>\
        <span><span class=\"swatch\" style=\"background:#fff;border:1px dashed #f0f\"></span>detection</span>\
        <span><span class=\"swatch\" style=\"background:#cfd2d6\"></span>road (with the map: sidewalks lighter, lane lines white, centre line yellow)</span>\
        <span>▶ SDV</span></p>";
    let mut intro = vec![
        "Bird's-eye views of sample scenes (rows) as each strategy (columns) labeled them: the street map, the region grid, \
         the region scores as a heat map, the selected regions shaded, every actor as its rotated box with a \
         heading tick, those the strategy's batches returned outlined in black, and the model's detections \
         dashed. An actor's fill opacity grows with its LiDAR points; hover a box for its track, class and \
         point count."
            .into(),
        "The simulator has no point cloud, only per-actor LiDAR point counts, so no points are drawn.".into(),
    ];
    if input.maps.is_none() {
        intro.push("No map was given (--map): no streets are drawn.".into());
    }
    if input.truth.is_none() {
        intro.push(
            "No ground truth was given (--truth): only the actors some batch returned are drawn.".into(),
        );
    }
    let header: String = std::iter::once("<tr><th>scene</th>".to_owned())
        .chain(input.strategies.iter().map(|s| format!("<th>{}</th>", bev::escape(&s.name))))
        .collect();
    let html = format!("{legend}<table class=\"views\">{header}</tr>\n{rows}</table>\n");
    (Section { id: "views".into(), title: "Bird's-eye views".into(), intro, html, figures: vec![] }, files)
}

fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 { xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, var.sqrt())
}

/// The experiment's learning curves and Table 1 (meanADE by action at the last iteration).
pub fn experiment(rows: &[ExperimentRow]) -> Result<Section, PlotError> {
    let active: Vec<&ExperimentRow> = rows.iter().filter(|r| r.experiment == "active").collect();
    let mut methods: Vec<&str> = Vec::new();
    for r in &active {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    let last = active.iter().map(|r| r.iteration).max().unwrap_or(0);
    let curve = |value: &str| -> Vec<Vec<(f64, f64)>> {
        methods
            .iter()
            .map(|m| {
                let mut by_it: BTreeMap<u32, Vec<&ExperimentRow>> = BTreeMap::new();
                for r in active.iter().filter(|r| r.method == *m) {
                    by_it.entry(r.iteration).or_default().push(r);
                }
                by_it
                    .values()
                    .filter_map(|rs| {
                        let ys: Vec<f64> = rs
                            .iter()
                            .filter_map(|r| r.values.get(value).copied())
                            .filter(|v| v.is_finite())
                            .collect();
                        let xs: Vec<f64> = rs.iter().map(|r| r.labeled_actors as f64).collect();
                        (!ys.is_empty()).then(|| (mean_sd(&xs).0, mean_sd(&ys).0))
                    })
                    .collect()
            })
            .collect()
    };
    let series: Vec<String> = methods.iter().map(|m| m.to_string()).collect();
    let figures = [("moving_mean_ade", "meanADE of moving actors"), ("mean_ade", "meanADE of all actors")]
        .into_iter()
        .map(|(col, what)| {
            let l = Lines {
                title: format!("{what} vs labeled actors"),
                x_label: "labeled actors (mean over seeds)".into(),
                y_label: "meanADE (m)".into(),
                series: series.clone(),
                points: curve(col),
            };
            Ok(Figure {
                key: format!("curve-{col}"),
                svg: lines_svg(&l)?,
                caption: format!("learning curve: {what}, mean over seeds"),
            })
        })
        .collect::<Result<_, PlotError>>()?;
    let cols = [
        ("straight_mean_ade", "Straight"),
        ("left_mean_ade", "Left"),
        ("right_mean_ade", "Right"),
        ("u_turn_mean_ade", "U-turn"),
        ("stationary_mean_ade", "Stationary"),
        ("moving_mean_ade", "moving"),
        ("mean_ade", "all"),
        ("moving_min_ade", "minADE moving"),
    ];
    let mut header = vec!["Selection"];
    header.extend(cols.iter().map(|c| c.1));
    header.push("labeled actors");
    let body: Vec<Vec<String>> = methods
        .iter()
        .map(|m| {
            let rs: Vec<&&ExperimentRow> =
                active.iter().filter(|r| r.method == *m && r.iteration == last).collect();
            let mut row = vec![m.to_string()];
            for (col, _) in cols {
                let xs: Vec<f64> = rs.iter().filter_map(|r| r.values.get(col).copied()).collect();
                row.push(if xs.is_empty() {
                    "–".into()
                } else {
                    let (m, s) = mean_sd(&xs);
                    format!("{m:.3} ± {s:.3}")
                });
            }
            row.push(format!(
                "{:.0}",
                mean_sd(&rs.iter().map(|r| r.labeled_actors as f64).collect::<Vec<_>>()).0
            ));
            row
        })
        .collect();
    let seeds: BTreeSet<u64> = active.iter().map(|r| r.seed).collect();
    Ok(Section {
        id: "experiment".into(),
        title: "Experiment: learning curves and Table 1".into(),
        intro: vec![format!(
            "From the experiment's results.parquet: meanADE (m) by high-level action at iteration {last}, mean ± \
             standard deviation over {} seeds (the paper's Table 1 layout), and the learning curves of every method.",
            seeds.len()
        )],
        html: table("table1", &header, &body),
        figures,
    })
}
