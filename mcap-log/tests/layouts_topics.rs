//! The dashboards in `dashboards/` name only topics and fields that our run logs have: every
//! Foxglove/Lichtblick message path and every PlotJuggler curve is resolved against the ros2msg
//! schemas recorded in an MCAP written by the real `RunLog` writer (and, when
//! `SPOOLBENCH_LAYOUT_MCAP` names bench-produced files, against those too). A Foxglove filter
//! (`/control{axis==1}.position_m`) must name a field of the message as well; the two-spool
//! layout shows each `/control` quantity of axis 0 and axis 1, checked on a two-axis log.

mod mcap_support;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use mcap_log::{CycleRecord, LogOptions, RunLog, Topic};
use mcap_support::{log_all, synthetic_run, temp_path};

/// One field of a ros2msg message definition.
#[derive(Debug, Clone)]
struct Field {
    type_name: String,
    is_array: bool,
}

/// The message definitions of one ros2msg schema text: the root (under the schema's name) and
/// every `MSG:` dependency, each a map field name -> field.
#[derive(Debug, Default)]
struct Definitions {
    root: String,
    types: BTreeMap<String, BTreeMap<String, Field>>,
}

const PRIMITIVES: [&str; 15] = [
    "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "float32", "float64", "string", "wstring",
];

/// Parses ros2msg text as ROS 2 bag tools concatenate it: the root definition, then sections
/// opened by a `=====` line and `MSG: pkg/Type`. Constants (`uint8 X=1`) are not fields.
fn parse_ros2msg(schema_name: &str, text: &str) -> Result<Definitions, String> {
    let mut defs = Definitions {
        root: schema_name.to_owned(),
        ..Default::default()
    };
    let mut current = schema_name.to_owned();
    defs.types.insert(current.clone(), BTreeMap::new());
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        if line.chars().all(|c| c == '=') {
            continue;
        }
        if let Some(name) = line.strip_prefix("MSG:") {
            current = name.trim().to_owned();
            defs.types.insert(current.clone(), BTreeMap::new());
            continue;
        }
        let mut parts = line.split_whitespace();
        let (Some(ty), Some(name)) = (parts.next(), parts.next()) else {
            return Err(format!(
                "{schema_name}: line {}: {raw:?} is not `type name`",
                n + 1
            ));
        };
        if name.contains('=') || parts.next().is_some_and(|p| p.starts_with('=')) {
            continue; // a constant
        }
        let (base, is_array) = match ty.find('[') {
            Some(i) => (&ty[..i], true),
            None => (ty, false),
        };
        // Bounded strings (`string<=10`) are strings.
        let base = base.split("<=").next().unwrap_or(base);
        defs.types
            .get_mut(&current)
            .expect("current section exists")
            .insert(
                name.to_owned(),
                Field {
                    type_name: base.to_owned(),
                    is_array,
                },
            );
    }
    Ok(defs)
}

impl Definitions {
    /// The definition a field type refers to: `pkg/Type` and `pkg/msg/Type` are one type.
    fn lookup(&self, type_name: &str) -> Option<&BTreeMap<String, Field>> {
        let short = |t: &str| t.replace("/msg/", "/");
        self.types
            .iter()
            .find(|(k, _)| short(k) == short(type_name))
            .map(|(_, v)| v)
    }

    /// Resolves a field path (`["stamp", "sec"]`, `["data[3]"]`) from the root: the primitive
    /// type it ends on (`None`: a message or a whole array); `Err` names the first segment that
    /// does not exist.
    fn resolve(&self, segments: &[&str]) -> Result<Option<String>, String> {
        let mut fields = self.lookup(&self.root).ok_or("no root definition")?;
        let mut it = segments.iter().peekable();
        while let Some(seg) = it.next() {
            let (name, indexed) = match seg.find('[') {
                Some(i) if seg.ends_with(']') => (&seg[..i], true),
                Some(_) => return Err(format!("malformed segment {seg:?}")),
                None => (*seg, false),
            };
            let f = fields
                .get(name)
                .ok_or_else(|| format!("no field {name:?} in {}", self.root))?;
            if indexed && !f.is_array {
                return Err(format!("{name:?} is not an array"));
            }
            if f.is_array && !indexed && it.peek().is_some() {
                return Err(format!("{name:?} is an array: index it"));
            }
            if PRIMITIVES.contains(&f.type_name.as_str()) {
                if it.peek().is_some() {
                    return Err(format!("{name:?} is a {}, it has no fields", f.type_name));
                }
                return Ok((!f.is_array || indexed).then(|| f.type_name.clone()));
            }
            fields = self
                .lookup(&f.type_name)
                .ok_or_else(|| format!("type {} of {name:?} is not defined", f.type_name))?;
        }
        // A path ending on a message (not a primitive) is fine for the raw-message panels.
        Ok(None)
    }
}

/// What an MCAP offers: per topic its schema definitions and how many messages it has.
struct McapTopics {
    topics: BTreeMap<String, (Definitions, u64)>,
}

fn read_topics(path: &Path) -> McapTopics {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut topics: BTreeMap<String, (Definitions, u64)> = BTreeMap::new();
    for msg in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let msg = msg.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let entry = topics.entry(msg.channel.topic.clone()).or_insert_with(|| {
            let schema = msg
                .channel
                .schema
                .as_ref()
                .expect("every channel has a schema");
            assert_eq!(schema.encoding, "ros2msg", "{}", msg.channel.topic);
            let text = std::str::from_utf8(&schema.data).expect("schema text is UTF-8");
            (parse_ros2msg(&schema.name, text).unwrap(), 0)
        });
        entry.1 += 1;
    }
    McapTopics { topics }
}

impl McapTopics {
    /// The longest topic that `path` starts with, followed by one of `separators` or the end.
    fn split<'p>(&self, path: &'p str, separators: &[char]) -> Option<(&str, &'p str)> {
        self.topics
            .keys()
            .filter(|t| {
                path.strip_prefix(t.as_str()).is_some_and(|rest| {
                    rest.is_empty() || rest.starts_with(|c| separators.contains(&c))
                })
            })
            .max_by_key(|t| t.len())
            .map(|t| (t.as_str(), &path[t.len()..]))
    }

    /// Checks one reference: its topic and the primitive type it ends on; `Err` says what is
    /// wrong with it.
    fn check(&self, reference: &str, style: PathStyle) -> Result<(String, Option<String>), String> {
        let seps: &[char] = match style {
            PathStyle::Foxglove => &['.', '{', '['],
            PathStyle::PlotJuggler => &['/'],
        };
        let (topic, rest) = self
            .split(reference, seps)
            .ok_or_else(|| format!("{reference:?}: no such topic in the MCAP"))?;
        let (defs, count) = &self.topics[topic];
        if *count == 0 {
            return Err(format!("{reference:?}: topic {topic} has no messages"));
        }
        let segments: Vec<String> = match style {
            // Message path syntax: `.field`, `[i]`, `{filter}`: filters select messages by a
            // field of their own, which must exist (a missing one selects nothing).
            PathStyle::Foxglove => {
                let mut without_filters = String::new();
                let mut filter = String::new();
                let mut depth = 0;
                for c in rest.chars() {
                    match c {
                        '{' => depth += 1,
                        '}' => {
                            depth -= 1;
                            let field = filter.split("==").next().unwrap_or("").trim();
                            let leaf = defs
                                .resolve(&field.split('.').collect::<Vec<_>>())
                                .map_err(|e| format!("{reference:?}: filter {filter:?}: {e}"))?;
                            if leaf.is_none() {
                                return Err(format!(
                                    "{reference:?}: filter {filter:?} is not on a value"
                                ));
                            }
                            filter.clear();
                        }
                        c if depth > 0 => filter.push(c),
                        c => without_filters.push(c),
                    }
                }
                without_filters
                    .split('.')
                    .filter(|s| !s.is_empty())
                    .map(str::to_owned)
                    .collect()
            }
            PathStyle::PlotJuggler => rest
                .split('/')
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect(),
        };
        let segments: Vec<&str> = segments.iter().map(String::as_str).collect();
        defs.resolve(&segments)
            .map(|leaf| (topic.to_owned(), leaf))
            .map_err(|e| format!("{reference:?}: {e}"))
    }
}

#[derive(Debug, Clone, Copy)]
enum PathStyle {
    Foxglove,
    PlotJuggler,
}

fn dashboards() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../dashboards")
}

/// Every message path the Foxglove/Lichtblick layout names, with where it is.
fn foxglove_references(layout: &serde_json::Value) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let panels = layout["configById"].as_object().expect("configById object");
    for (id, cfg) in panels {
        if let Some(paths) = cfg.get("paths").and_then(|p| p.as_array()) {
            for p in paths {
                let v = p["value"].as_str().expect("path value is a string");
                out.push((format!("{id} paths"), v.to_owned()));
            }
        }
        for key in ["topicPath", "topicToRender", "diffTopicPath"] {
            if let Some(v) = cfg
                .get(key)
                .and_then(|v| v.as_str())
                .filter(|v| !v.is_empty())
            {
                out.push((format!("{id} {key}"), v.to_owned()));
            }
        }
    }
    out
}

/// The panel ids a mosaic layout tree places.
fn mosaic_leaves(node: &serde_json::Value, out: &mut BTreeSet<String>) {
    match node {
        serde_json::Value::String(id) => {
            out.insert(id.clone());
        }
        serde_json::Value::Object(o) => {
            mosaic_leaves(&o["first"], out);
            mosaic_leaves(&o["second"], out);
        }
        other => panic!("not a mosaic node: {other}"),
    }
}

/// The layout for one-axis runs (and logs written before the `axis` field).
const ONE_AXIS_LAYOUT: &str = "spoolbench.foxglove-layout.json";
/// The layout for runs of two axes: every `/control` series filtered to axis 0 or axis 1.
const TWO_SPOOLS_LAYOUT: &str = "spoolbench-two-spools.foxglove-layout.json";

fn foxglove_layout() -> serde_json::Value {
    foxglove_layout_file(ONE_AXIS_LAYOUT)
}

fn foxglove_layout_file(name: &str) -> serde_json::Value {
    let path = dashboards().join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn plotjuggler_curves() -> Vec<String> {
    let path = dashboards().join("spoolbench.plotjuggler.xml");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let doc =
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(doc.root_element().tag_name().name(), "root");
    assert!(
        doc.descendants()
            .any(|n| n.has_tag_name("plugin") && n.attribute("ID") == Some("DataLoad MCAP")),
        "the layout names the MCAP loader"
    );
    doc.descendants()
        .filter(|n| n.has_tag_name("curve"))
        .map(|n| n.attribute("name").expect("curve has a name").to_owned())
        .collect()
}

/// Whether a plot can draw a field of this type (numbers and booleans, one value per message).
fn is_plottable(leaf: Option<&str>) -> bool {
    leaf.is_some_and(|t| !matches!(t, "string" | "wstring"))
}

/// Checks the one-axis layouts against the MCAP at `path`; returns the problems and the topics
/// used.
fn check_layouts(path: &Path) -> (Vec<String>, BTreeSet<String>) {
    let (mut problems, mut used) = check_foxglove_layout(path, ONE_AXIS_LAYOUT);
    let mcap = read_topics(path);
    for curve in plotjuggler_curves() {
        match mcap.check(&curve, PathStyle::PlotJuggler) {
            Ok((topic, leaf)) => {
                if !is_plottable(leaf.as_deref()) {
                    problems.push(format!(
                        "plotjuggler layout: {curve:?} is a {leaf:?}, not a number"
                    ));
                }
                used.insert(topic);
            }
            Err(e) => problems.push(format!("plotjuggler layout: {e}")),
        }
    }
    (problems, used)
}

/// Checks the Foxglove layout `name` against the MCAP at `path`.
fn check_foxglove_layout(path: &Path, name: &str) -> (Vec<String>, BTreeSet<String>) {
    let mcap = read_topics(path);
    let mut problems = Vec::new();
    let mut used = BTreeSet::new();
    for (where_, reference) in foxglove_references(&foxglove_layout_file(name)) {
        match mcap.check(&reference, PathStyle::Foxglove) {
            Ok((topic, leaf)) => {
                if where_.starts_with("Plot!") && !is_plottable(leaf.as_deref()) {
                    problems.push(format!(
                        "{name}, {where_}: {reference:?} is a {leaf:?}, not a number"
                    ));
                }
                used.insert(topic);
            }
            Err(e) => problems.push(format!("{name}, {where_}: {e}")),
        }
    }
    (problems, used)
}

fn bench_like_mcap(name: &str) -> PathBuf {
    let run = synthetic_run(1000.0, 1.0);
    let path = temp_path(name);
    let log = RunLog::create_with_options(&path, &run.meta, &LogOptions::default()).unwrap();
    log_all(&log, &run);
    log.finish(&run.summary).unwrap();
    path
}

#[test]
fn every_topic_and_field_of_both_layouts_exists_in_a_run_log() {
    let path = bench_like_mcap("layouts");
    let (problems, used) = check_layouts(&path);
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    // The dashboards cover what an engineer looks at: control, timing, the bus, the events.
    for topic in [Topic::Control, Topic::Timing, Topic::Frames, Topic::Events] {
        assert!(
            used.contains(topic.topic()),
            "no layout shows {}",
            topic.topic()
        );
    }
    std::fs::remove_file(&path).ok();
}

#[test]
fn the_foxglove_layouts_place_every_configured_panel() {
    for name in [ONE_AXIS_LAYOUT, TWO_SPOOLS_LAYOUT] {
        places_every_configured_panel(&foxglove_layout_file(name));
    }
}

fn places_every_configured_panel(layout: &serde_json::Value) {
    let mut placed = BTreeSet::new();
    mosaic_leaves(&layout["layout"], &mut placed);
    let configured: BTreeSet<String> = layout["configById"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    assert_eq!(placed, configured);
    for id in &configured {
        let kind = id.split('!').next().unwrap();
        assert!(
            ["Plot", "RawMessages", "StateTransitions"].contains(&kind),
            "{id}: panel type not among those the README documents"
        );
    }
}

#[test]
fn the_checker_rejects_what_does_not_exist() {
    let path = bench_like_mcap("layouts-negative");
    let mcap = read_topics(&path);
    for (bad, style) in [
        ("/control.ref_positon_m", PathStyle::Foxglove),
        ("/controls.ref_position_m", PathStyle::Foxglove),
        ("/control.stamp.seconds", PathStyle::Foxglove),
        ("/control.position_m.x", PathStyle::Foxglove),
        ("/timing/wake_latency", PathStyle::PlotJuggler),
        ("/can/frames/id[0]", PathStyle::PlotJuggler),
        ("/events/DEBUG", PathStyle::PlotJuggler),
    ] {
        assert!(mcap.check(bad, style).is_err(), "{bad} accepted");
    }
    for bad in [
        "/control{axsi==1}.position_m",
        "/control{stamp==1}.position_m",
        "/control{axis==1}.positon_m",
    ] {
        assert!(
            mcap.check(bad, PathStyle::Foxglove).is_err(),
            "{bad} accepted"
        );
    }
    for (good, style) in [
        ("/control{axis==1}.position_m", PathStyle::Foxglove),
        ("/control.stamp.sec", PathStyle::Foxglove),
        ("/can/frames.data[0]", PathStyle::Foxglove),
        ("/events{level==4}.text", PathStyle::Foxglove),
        ("/timing/histogram/counts[2]", PathStyle::PlotJuggler),
    ] {
        assert_eq!(mcap.check(good, style).map(|_| ()), Ok(()), "{good}");
    }
    // What a plot could not draw: text, a whole array, a message.
    for (path, style) in [
        ("/events.text", PathStyle::Foxglove),
        ("/can/frames/data", PathStyle::PlotJuggler),
        ("/control/stamp", PathStyle::PlotJuggler),
    ] {
        let (_, leaf) = mcap.check(path, style).unwrap();
        assert!(!is_plottable(leaf.as_deref()), "{path}: {leaf:?}");
    }
    let (_, leaf) = mcap
        .check("/control.x4_hat_m_s3", PathStyle::Foxglove)
        .unwrap();
    assert_eq!(leaf.as_deref(), Some("float64"));
    std::fs::remove_file(&path).ok();
}

/// A run log the HIL bench produced (`spoolbench run --case 3 --controller C1-pred --rate 1000
/// --delay 1 --duration 0.5`: core, daemon and emulator over CAN-over-UDP), kept in
/// `dashboards/testdata/` so that the layouts are checked against the real thing on every run.
#[test]
fn layouts_match_the_kept_bench_run_log() {
    let path = dashboards().join("testdata/bench-run-case3-C1pred.mcap");
    let (problems, used) = check_layouts(&path);
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    assert!(used.len() >= 4, "{used:?}");
    // It is the bench's file: written by the daemon, with frames both ways and events.
    let file = mcap_log::read_run(&path).unwrap();
    assert!(file.is_complete());
    assert!(!file.frames.is_empty() && !file.events.is_empty() && !file.timing.is_empty());
    let meta = file.metadata.as_ref().expect("spoolbench.run metadata");
    assert!(
        meta.config_toml.contains("transport"),
        "a bench configuration"
    );
}

/// Bench-produced run logs named in `SPOOLBENCH_LAYOUT_MCAP` (colon-separated paths), e.g. by
/// the end-to-end bench tests; skipped with a note when the variable is unset.
#[test]
fn layouts_match_bench_produced_run_logs() {
    let Some(list) = std::env::var_os("SPOOLBENCH_LAYOUT_MCAP") else {
        eprintln!("NOTE: SPOOLBENCH_LAYOUT_MCAP unset: no bench-produced MCAP checked here");
        return;
    };
    let paths: Vec<PathBuf> = std::env::split_paths(&list).collect();
    assert!(!paths.is_empty(), "SPOOLBENCH_LAYOUT_MCAP names no file");
    for path in paths {
        let (problems, _) = check_layouts(&path);
        assert!(
            problems.is_empty(),
            "{}:\n{}",
            path.display(),
            problems.join("\n")
        );
    }
}

/// A two-axis run log: the synthetic run's `/control` of axis 0 and a copy of it as axis 1.
fn two_axis_mcap(name: &str) -> PathBuf {
    let mut run = synthetic_run(1000.0, 1.0);
    run.meta.run.axes = 2;
    let path = temp_path(name);
    let log = RunLog::create_with_options(&path, &run.meta, &LogOptions::default()).unwrap();
    log_all(&log, &run);
    for c in &run.cycles {
        assert!(log.log_cycle(&CycleRecord { axis: 1, ..*c }));
    }
    log.finish(&run.summary).unwrap();
    path
}

#[test]
fn the_two_spool_layout_shows_each_control_quantity_of_both_axes() {
    let path = two_axis_mcap("layouts-two-axes");
    let (problems, used) = check_foxglove_layout(&path, TWO_SPOOLS_LAYOUT);
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    assert!(used.contains(Topic::Control.topic()), "{used:?}");
    // the filters select records that exist: both axes are on /control
    let file = mcap_log::read_run(&path).unwrap();
    assert_eq!(file.axis_cycles(0).count(), file.axis_cycles(1).count());
    assert!(file.axis_cycles(1).count() > 0);
    // every /control series names its axis, and each /control quantity the one-axis layout
    // plots is there for axis 0 and for axis 1
    let one: BTreeSet<String> = foxglove_references(&foxglove_layout())
        .into_iter()
        .filter_map(|(_, r)| r.strip_prefix("/control.").map(str::to_owned))
        .collect();
    assert!(one.len() >= 5, "{one:?}");
    let mut two = BTreeSet::new();
    for (where_, r) in foxglove_references(&foxglove_layout_file(TWO_SPOOLS_LAYOUT)) {
        if r.starts_with("/control") && !r.starts_with("/control/") {
            let rest = r
                .strip_prefix("/control{axis==")
                .unwrap_or_else(|| panic!("{where_}: {r:?} names no axis"));
            let (axis, field) = rest.split_once("}.").expect("a filtered field");
            two.insert((axis.to_owned(), field.to_owned()));
        }
    }
    for field in &one {
        for axis in ["0", "1"] {
            assert!(
                two.contains(&(axis.to_owned(), field.clone())),
                "{TWO_SPOOLS_LAYOUT}: no axis {axis} {field}"
            );
        }
    }
    // a log written before the axis field has none to filter on: the one-axis layout is for it
    let kept = dashboards().join("testdata/bench-run-case3-C1pred.mcap");
    let old = read_topics(&kept);
    assert!(old
        .check("/control{axis==1}.position_m", PathStyle::Foxglove)
        .is_err());
    std::fs::remove_file(&path).ok();
}
