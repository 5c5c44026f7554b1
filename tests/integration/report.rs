//! `tessera report` (issue 18, item 1): the demo writes its report; `tessera report` renders the
//! same ledgers again and an experiment's results; each page passes a real browser (headless
//! Chromium: no console error, no request, every figure present and not blank) and one
//! histogram equals a DuckDB query of the ledgers (`tests/readers/check_report.py`).

use std::path::Path;
use std::process::Output;

use crate::util::{python, repo_root, temp_dir, tessera, wait};

fn check_page(report: &Path, ledgers: Option<&Path>) -> String {
    let o = run_check(report, ledgers);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "browser check failed:\n{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

fn run_check(report: &Path, ledgers: Option<&Path>) -> Output {
    let mut c = python();
    c.arg(repo_root().join("tests/readers/check_report.py")).arg(report);
    if let Some(l) = ledgers {
        c.arg("--ledgers").arg(l);
    }
    wait(
        c.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap(),
        "check_report.py",
    )
}

fn report(args: &[&str]) -> Output {
    let child = tessera()
        .arg("report")
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait(child, "tessera report")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn issue_18_the_demo_report_renders_offline_and_its_histogram_equals_duckdb() {
    let dir = temp_dir("report-demo");
    let demo = dir.join("demo");
    let child = tessera()
        .args(["demo", "--scenes", "300", "--budget", "100", "--out", demo.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let o = wait(child, "tessera demo");
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "demo failed: {stderr}");
    let page = demo.join("report").join("index.html");
    assert!(stderr.contains(&format!("demo: report: {}", page.display())), "{stderr}");
    for s in [
        "turning/cost",
        "fine buys",
        "that coarse buys",
        "turning actors (left or right turn) per unit of cost",
    ] {
        assert!(stdout.contains(s), "headline lacks {s}:\n{stdout}");
    }
    let out = check_page(&demo.join("report"), Some(&demo));
    assert!(out.contains("browser:") && out.contains("duckdb:"), "{out}");
    // The demo draws the simulator's map under every view: each scene has a road.
    let views: Vec<_> =
        std::fs::read_dir(demo.join("report/views")).unwrap().map(|e| e.unwrap().path()).collect();
    assert!(!views.is_empty());
    for v in &views {
        let svg = std::fs::read_to_string(v).unwrap();
        assert!(svg.contains(r#"<polygon class="map-road""#), "{} draws no road", v.display());
    }

    // comparison.json is the report's comparison, and the per-region sum is kept apart from
    // the distinct-detection entropy it used to be confused with.
    let comparison = json(&demo.join("comparison.json"));
    let in_report = json(&demo.join("report/report.json"))["comparison"].clone();
    assert_eq!(comparison, in_report);
    for r in comparison.as_array().unwrap() {
        let (distinct, region) =
            (r["entropy_per_cost"].as_f64().unwrap(), r["region_entropy_per_cost"].as_f64().unwrap());
        assert!(distinct > 0.0 && distinct <= region + 1e-9, "{}: {distinct} vs {region}", r["strategy"]);
        assert_eq!(
            r["budget"].as_f64().unwrap(),
            200.0,
            "{}: budgets read from the batch summaries",
            r["strategy"]
        );
    }

    // `tessera report` over two of the ledgers: the same histograms for them, side by side.
    let out = dir.join("r");
    let d = |p: &str| demo.join(p).to_str().unwrap().to_owned();
    let args = [
        "--data",
        &d("dataset"),
        "--ledger",
        &d("fine/ledger"),
        "--ledger",
        &d("coarse/ledger"),
        "--truth",
        &d("truth/labels"),
        "--map",
        &d("truth/map"),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = report(&args);
    assert!(o.status.success(), "report failed: {}", String::from_utf8_lossy(&o.stderr));
    let hist = |v: &serde_json::Value, key: &str| -> Vec<serde_json::Value> {
        let h = v["histograms"].as_array().unwrap().iter().find(|h| h["key"] == key).unwrap().clone();
        h["series"].as_array().unwrap().clone()
    };
    let (two, four) = (json(&out.join("report.json")), json(&demo.join("report/report.json")));
    for key in ["action", "speed", "distance", "lidar", "class"] {
        assert_eq!(hist(&two, key)[..], hist(&four, key)[..2], "{key}");
    }
    // An identical rerun is a no-op that says so; the page is not rewritten.
    let before = std::fs::metadata(out.join("index.html")).unwrap().modified().unwrap();
    let o = report(&args);
    assert!(o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("nothing written"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(std::fs::metadata(out.join("index.html")).unwrap().modified().unwrap(), before);

    // A map that does not cover the scenes drawn is refused, naming them; nothing is written.
    let partial = dir.join("partial-map");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::write(partial.join("_coverage-0-1.json"), "{\"scenes\": [[0, 1]]}\n").unwrap();
    let mut bad = args.to_vec();
    let at = bad.iter().position(|a| *a == "--map").unwrap() + 1;
    let (partial, elsewhere) =
        (partial.to_str().unwrap().to_owned(), dir.join("r2").to_str().unwrap().to_owned());
    bad[at] = &partial;
    let last = bad.len() - 1;
    bad[last] = &elsewhere;
    let o = report(&bad);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("map: the map") && stderr.contains("does not cover"), "{stderr}");
    assert!(!dir.join("r2").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_18_an_experiments_report_shows_table_1_and_its_learning_curves() {
    let dir = temp_dir("report-experiment");
    let exp = repo_root().join("docs/experiments/learned-model");
    let out = dir.join("r");
    let o = report(&["--experiment", exp.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "report failed: {}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    // Table 1 as results.md states it (mean ± sd over seeds, the same rows).
    let md = std::fs::read_to_string(exp.join("results.md")).unwrap();
    let row = md.lines().find(|l| l.starts_with("| Random Scenes |")).unwrap();
    let straight = row.split('|').nth(2).unwrap().trim();
    assert!(html.contains(&format!("<td>random-scenes</td><td>{straight}</td>")), "{straight}");
    check_page(&out, None);

    // The check fails on a blank figure, and on a page that asks the network for anything.
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    let (start, end) = (html.find("<figure class=\"plot\"").unwrap(), html.find("</figure>").unwrap());
    let figure = &html[start..end];
    let svg_at = figure.find("<svg").unwrap();
    let blank = format!(
        "{}<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"560\" height=\"330\"><rect width=\"560\" height=\"330\" fill=\"#fff\"/></svg>",
        &figure[..svg_at]
    );
    let broken = [
        ("blank (only", html.replacen(figure, &blank, 1)),
        (
            "requests other than the page",
            html.replacen("</body>", "<img src=\"http://127.0.0.1:9/x.png\"></body>", 1),
        ),
    ];
    for (problem, page) in broken {
        std::fs::write(out.join("index.html"), page).unwrap();
        let o = run_check(&out, None);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && stderr.contains(problem), "{problem}: {stderr}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn issue_18_report_refuses_what_it_cannot_draw() {
    let dir = temp_dir("report-refusals");
    std::fs::create_dir_all(dir.join("mine")).unwrap();
    std::fs::write(dir.join("mine/notes.txt"), "mine").unwrap();
    let out = dir.join("r").to_str().unwrap().to_owned();
    let missing = dir.join("nope").to_str().unwrap().to_owned();
    let exp = repo_root().join("docs/experiments/learned-model").to_str().unwrap().to_owned();
    let mine = dir.join("mine").to_str().unwrap().to_owned();
    let cases: [(&[&str], &str); 4] = [
        (&["--out", &out], "nothing to report"),
        (&["--ledger", &missing, "--out", &out], "--ledger needs --data"),
        (&["--experiment", &missing, "--out", &out], "results.parquet: missing"),
        (&["--experiment", &exp, "--out", &mine], "is not a previous report"),
    ];
    for (args, message) in cases {
        let o = report(args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(message), "{args:?}: {stderr}");
    }
    assert!(!dir.join("r").exists());
    assert_eq!(std::fs::read_to_string(dir.join("mine/notes.txt")).unwrap(), "mine");
    std::fs::remove_dir_all(&dir).unwrap();
}
