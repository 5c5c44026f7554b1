use std::collections::BTreeSet;

use super::*;

fn file(text: &str) -> Layers {
    Layers { file: Some(("t.toml".into(), text.into())), env: Vec::new() }
}

fn env(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
    pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
}

fn issues(layers: &Layers) -> Vec<Issue> {
    load(layers).expect_err("the layers are invalid").issues
}

fn template_leaves(t: &toml::Table, prefix: &str, out: &mut BTreeSet<String>) {
    for (k, v) in t {
        let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(sub) => template_leaves(sub, &p, out),
            _ => {
                out.insert(p);
            }
        }
    }
}

#[test]
fn the_template_parses_strictly_to_the_defaults_and_has_every_key() {
    let parsed: Config = toml::from_str(DEFAULT_TOML).unwrap();
    assert_eq!(parsed, Config::default());
    let mut in_template = BTreeSet::new();
    template_leaves(&toml::from_str(DEFAULT_TOML).unwrap(), "", &mut in_template);
    let schema: BTreeSet<String> = leaf_paths().into_iter().collect();
    assert_eq!(in_template, schema);
    // Each key has its own comment line right above it, or shares the one of a group.
    assert_eq!(schema.len(), 30);
    // The defaults pass the range checks, and the template loads with the file's origin.
    assert_eq!(Config::default().problems(), vec![]);
    let r = load(&file(DEFAULT_TOML)).unwrap();
    assert_eq!(r.config, Config::default());
    assert_eq!(r.origins["transport.service"], Origin::File { path: "t.toml".into(), line: 12, col: 1 });
}

#[test]
fn an_empty_file_and_no_environment_give_the_defaults() {
    let r = load(&Layers::default()).unwrap();
    assert_eq!(r.config, Config::default());
    assert!(r.origins.values().all(|o| *o == Origin::Default));
    assert_eq!(load(&file("")).unwrap().config, Config::default());
}

#[test]
fn the_defaults_match_the_flags_they_replace() {
    let c = Config::default();
    // The commands take part in acknowledgements; the library leaves them off.
    let mut transport = TransportConfig::default();
    transport.acks.enabled = true;
    assert_eq!(c.transport, transport);
    assert_eq!(c.cost, CostModel::PAPER);
    assert_eq!(c.grid_shape().unwrap().to_string(), "20x20");
    assert_eq!(c.strategy().unwrap(), StrategyConfig::default());
    assert_eq!(c.reserve(), ReserveConfig::DEFAULT);
}

#[test]
fn precedence_is_defaults_then_file_then_environment() {
    let mut layers =
        file("[select]\nstrategy = \"coarse\"\nseed = 7\n[transport]\npublish_timeout_ms = 100\n");
    let r = load(&layers).unwrap();
    assert_eq!((r.config.select.strategy.as_str(), r.config.select.seed), ("coarse", 7));
    assert_eq!(r.config.select.min_actors, 5);
    assert_eq!(r.origins["select.seed"], Origin::File { path: "t.toml".into(), line: 3, col: 1 });
    assert_eq!(r.origins["select.min_actors"], Origin::Default);

    layers.env = env(&[
        ("TESSERA_SELECT__STRATEGY", "random-scenes"),
        ("TESSERA_TRANSPORT__PUBLISH_TIMEOUT_MS", "250"),
        ("TESSERA_COST__CLASS_WEIGHTS__VEHICLE", "2"),
        ("TESSERA_LOG", "debug"),
        ("TESSERA_PYTHON", "/usr/bin/python3"),
        ("TESSERA_BENCH_SCENES", "10"),
        ("PATH", "/bin"),
    ]);
    let r = load(&layers).unwrap();
    assert_eq!(r.config.select.strategy, "random-scenes");
    assert_eq!(r.config.select.seed, 7);
    assert_eq!(r.config.transport.publish_timeout_ms, 250);
    let weights: Vec<(&str, f64)> = r.config.cost.class_weights.iter().collect();
    assert_eq!(weights, [("vehicle", 2.0)]);
    assert_eq!(r.origins["select.strategy"], Origin::Env("TESSERA_SELECT__STRATEGY".into()));
}

#[test]
fn every_problem_is_reported_at_once_with_its_path_and_origin() {
    let text = "\
[transport]
max_slice_len = 8
publish_timout_ms = 5
tick_ms = 0

[aggregate]
roll_secs = nan
roll_scenes = -3

[grid]
rows = 0

[cost]
per_actor = inf
per_region = -1.0

[cost.class_weights]
truck = 2.0

[select]
strategy = \"finest\"
seed = \"zero\"
reserve_quantile = 1.5

[colour]
x = 1
";
    let mut layers = file(text);
    layers.env =
        env(&[("TESSERA_SELECT__MIN_ACTOR", "3"), ("TESSERA_GRID__COLS", "[1"), ("TESSERA_GRID_ROWS", "4")]);
    let got = issues(&layers);
    let lines: Vec<String> = got.iter().map(|i| i.to_string()).collect();
    let has = |needle: &str| assert!(lines.iter().any(|l| l.contains(needle)), "no {needle:?} in {lines:#?}");
    has("t.toml:3:1: transport.publish_timout_ms: unknown key (did you mean transport.publish_timeout_ms?)");
    has("t.toml:7:1: aggregate.roll_secs: NaN is not a finite number");
    has("t.toml:8:1: aggregate.roll_scenes: -3 is negative");
    has("t.toml:14:1: cost.per_actor: inf is not a finite number");
    has("t.toml:22:1: select.seed: expected integer, found string");
    has("t.toml:25:2: colour: unknown key");
    has(
        "environment TESSERA_SELECT__MIN_ACTOR: names no configuration key (did you mean TESSERA_SELECT__MIN_ACTORS?)",
    );
    has("environment TESSERA_GRID__COLS: grid.cols: value is not a TOML value");
    has("environment TESSERA_GRID_ROWS: names no configuration key (did you mean TESSERA_GRID__ROWS?)");
    assert_eq!(got.len(), 9, "{lines:#?}");

    // Once the types are right, the range checks report every remaining problem together.
    let text = "\
[transport]
max_slice_len = 8
tick_ms = 0
service = \"a/b\"

[grid]
rows = 0

[cost]
per_region = -1.0

[select]
strategy = \"finest\"
reserve_quantile = 1.5
";
    let mut layers = file(text);
    layers.env = env(&[("TESSERA_AGGREGATE__MAX_PENDING", "0")]);
    let got = issues(&layers);
    let paths: Vec<(&str, String)> = got.iter().map(|i| (i.path.as_str(), i.origin.to_string())).collect();
    assert_eq!(
        paths,
        vec![
            ("transport.service", "t.toml:4:1".to_owned()),
            ("transport.tick_ms", "t.toml:3:1".to_owned()),
            ("transport.max_slice_len", "t.toml:2:1".to_owned()),
            ("aggregate.max_pending", "environment TESSERA_AGGREGATE__MAX_PENDING".to_owned()),
            ("grid.rows", "t.toml:7:1".to_owned()),
            ("cost.per_region", "t.toml:10:1".to_owned()),
            ("select.strategy", "t.toml:13:1".to_owned()),
            ("select.reserve_quantile", "t.toml:14:1".to_owned()),
        ]
    );
    assert!(got[6].to_string().contains("\"finest\" is not a strategy (known: fine, coarse"), "{}", got[6]);
}

#[test]
fn every_syntax_error_is_reported_with_its_line() {
    let got = issues(&file("[transport\nservice = \"x\"\n[select]\nseed = = 3\n"));
    let origins: Vec<String> = got.iter().map(|i| i.origin.to_string()).collect();
    assert!(got.len() >= 2, "{got:#?}");
    assert!(origins.iter().any(|o| o.starts_with("t.toml:1:")), "{origins:?}");
    assert!(origins.iter().any(|o| o.starts_with("t.toml:4:")), "{origins:?}");
    assert!(got.iter().all(|i| matches!(i.problem, Problem::Syntax(_))));
}

#[test]
fn an_environment_value_nan_or_too_large_names_its_key() {
    let got = issues(&Layers {
        file: None,
        env: env(&[
            ("TESSERA_AGGREGATE__ROLL_SECS", "nan"),
            ("TESSERA_SELECT__MIN_ACTORS", "5000000000"),
            ("TESSERA_TRANSPORT__OVERFLOW", "sometimes"),
            ("TESSERA_SELECT__SEED", "1\nx = 2"),
        ]),
    });
    let paths: BTreeSet<&str> = got.iter().map(|i| i.path.as_str()).collect();
    assert_eq!(
        paths,
        BTreeSet::from(["aggregate.roll_secs", "select.min_actors", "transport.overflow", "select.seed"]),
        "{got:#?}"
    );
    assert!(got.iter().all(|i| matches!(i.origin, Origin::Env(_))));
}

#[test]
fn environment_names_map_back_to_one_key_and_other_variables_are_left_alone() {
    // The rule is invertible: no key has "__" or an edge underscore, so splitting a name at
    // "__" gives back its path.
    for path in leaf_paths() {
        for level in path.split('.') {
            assert!(!level.contains("__") && !level.starts_with('_') && !level.ends_with('_'), "{path}");
        }
        let name = env_name(&path);
        let back = name.strip_prefix("TESSERA_").unwrap().split("__").collect::<Vec<_>>().join(".");
        assert_eq!(back.to_ascii_lowercase(), path);
    }
    assert_eq!(env_name("transport.publish_timeout_ms"), "TESSERA_TRANSPORT__PUBLISH_TIMEOUT_MS");
    assert_eq!(env_name("cost.class_weights.vehicle"), "TESSERA_COST__CLASS_WEIGHTS__VEHICLE");
    // Variables of other parts of Tessera (not TESSERA_<SECTION>_…) are not configuration.
    let others = env(&[
        ("TESSERA_CONFIG", "x.toml"),
        ("TESSERA_LOG", "debug"),
        ("TESSERA_PYTHON", "/usr/bin/python3"),
        ("TESSERA_MANIFEST", "m"),
        ("TESSERA_BENCH_SCENES", "10"),
        ("TESSERA_LABELS_CRASH_DIR", "/tmp"),
    ]);
    assert_eq!(load(&Layers { file: None, env: others }).unwrap().config, Config::default());
}

#[test]
fn the_class_vocabulary_and_weights_by_name_are_checked_with_their_paths() {
    let problems =
        |text: &str| -> Vec<String> { issues(&file(text)).iter().map(|i| i.to_string()).collect() };
    // A weight for a class not in the list, and a negative one.
    let got = problems("[cost.class_weights]\ntruck = 2.0\npedestrian = -1\n");
    assert_eq!(got.len(), 2, "{got:#?}");
    assert!(got[0].starts_with("t.toml:3:1: cost.class_weights.pedestrian: "), "{got:#?}");
    assert!(
        got[1].contains("t.toml:2:1: cost.class_weights.truck: ") && got[1].contains("not a class"),
        "{got:#?}"
    );
    // With the class in the list, the weight is taken, by name, in vocabulary order.
    let four = "[classes]\nnames = [\"vehicle\", \"pedestrian\", \"cyclist\", \"truck\"]\n";
    let r = load(&file(&format!("{four}[cost.class_weights]\ntruck = 2.0\n"))).unwrap();
    let v = r.config.classes().unwrap();
    let m = r.config.cost_model().unwrap();
    let costs: Vec<f64> = v.ids().map(|c| m.actor_cost(c)).collect();
    assert_eq!(costs, [1.0, 1.0, 1.0, 2.0]);
    // The environment names a weight by its class in capitals.
    let mut layers = file(four);
    layers.env = env(&[("TESSERA_COST__CLASS_WEIGHTS__TRUCK", "3")]);
    let r = load(&layers).unwrap();
    assert_eq!(r.config.cost_model().unwrap().actor_cost(v.id("truck").unwrap()), 3.0);
    assert_eq!(
        r.origins["cost.class_weights.truck"],
        Origin::Env("TESSERA_COST__CLASS_WEIGHTS__TRUCK".into())
    );
    // NaN and inf are refused by the loader, naming the key.
    let got = problems("[cost.class_weights]\nvehicle = nan\n");
    assert!(got[0].contains("cost.class_weights.vehicle: NaN is not a finite number"), "{got:#?}");
    // Bad lists: empty, too many, a bad name, a duplicate — each names classes.names.
    let many: Vec<String> = (0..17).map(|i| format!("\"c{i}\"")).collect();
    for (names, needle) in [
        ("[]".to_owned(), "empty"),
        (format!("[{}]", many.join(", ")), "17 classes are more than the most supported, 16"),
        ("[\"car\", \"Truck\"]".to_owned(), "\"Truck\" (position 1)"),
        ("[\"car\", \"car\"]".to_owned(), "appears twice"),
    ] {
        let got = problems(&format!("[classes]\nnames = {names}\n"));
        assert_eq!(got.len(), 1, "{got:#?}");
        assert!(got[0].starts_with("t.toml:2:1: classes.names: ") && got[0].contains(needle), "{got:#?}");
    }
}

#[test]
fn show_renders_the_effective_config_with_origins_and_parses_back() {
    let r = load(&Layers {
        file: Some(("t.toml".into(), "[grid]\nrows = 4\n".into())),
        env: env(&[("TESSERA_GRID__COLS", "5")]),
    })
    .unwrap();
    let text = r.render();
    assert!(text.contains("rows = 4  # t.toml:2:1\n"), "{text}");
    assert!(text.contains("cols = 5  # environment TESSERA_GRID__COLS\n"), "{text}");
    assert!(text.contains("[cost.class_weights]\n"), "{text}");
    assert!(text.contains("names = [\"vehicle\", \"pedestrian\", \"cyclist\"]  # default\n"), "{text}");
    // In the order of the defaults file.
    let keys = |t: &str| -> Vec<String> {
        t.lines()
            .filter(|l| !l.starts_with('#') && l.contains(" = "))
            .map(|l| l.split(" = ").next().unwrap().to_owned())
            .collect()
    };
    assert_eq!(keys(&text), keys(DEFAULT_TOML));
    let back: Config = toml::from_str(&text).unwrap();
    assert_eq!(back, r.config);
}
