//! The docs: README.md stays short and opens with the two commands that do everything, every
//! relative link in README.md and docs/*.md resolves, and the figures the pages quote from code
//! or files are the real ones: the world's numbers against `ScenarioConfig::default()` and the
//! constants in the source, the vehicle's parameters and streams against its tables, and the
//! evaluation tables against the `reforest eval --compare --json` results kept in models/.
//!
//! Plain string code on purpose: a phrase a page quotes is rebuilt from the code's value and
//! looked for in the page (whitespace squashed, so line wrapping does not matter).

use std::path::{Path, PathBuf};

use reforest_sim::ScenarioConfig;
use serde_json::Value;

/// The README's size limit: it is the front page, the reference lives in docs/.
const README_MAX_BYTES: usize = 10 * 1024;

/// The reference pages, each linked from the README and from docs/README.md.
const PAGES: [&str; 5] = [
    "world.md",
    "flight-stack.md",
    "agent.md",
    "training.md",
    "results.md",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    let path = root().join(rel);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// README.md and every docs/*.md, as (path relative to the root, text).
fn markdown_files() -> Vec<(String, String)> {
    let mut files = vec![("README.md".to_string(), read("README.md"))];
    let mut docs: Vec<String> = std::fs::read_dir(root().join("docs"))
        .expect("docs/ exists")
        .map(|e| e.expect("a directory entry").file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".md"))
        .collect();
    docs.sort();
    for name in docs {
        let rel = format!("docs/{name}");
        let text = read(&rel);
        files.push((rel, text));
    }
    files
}

/// Every run of whitespace as one space, so wrapped lines read as one.
fn squash(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Asserts that `page` (its text `text`) says `phrase`.
fn quotes(page: &str, text: &str, phrase: &str) {
    assert!(
        squash(text).contains(&squash(phrase)),
        "{page} should say `{phrase}` (the figure comes from the code; fix the page or the code)"
    );
}

/// The lines of `text` outside fenced code blocks.
fn prose_lines(text: &str) -> Vec<&str> {
    let mut fenced = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced {
            out.push(line);
        }
    }
    out
}

/// The body of the first fenced code block of language `lang`.
fn fenced_block(text: &str, lang: &str) -> String {
    let open = format!("```{lang}\n");
    let start = text
        .find(&open)
        .unwrap_or_else(|| panic!("no ```{lang} block"))
        + open.len();
    let len = text[start..].find("```").expect("the block is closed");
    text[start..start + len].to_string()
}

// ---------------------------------------------------------------------------------------------
// The README

#[test]
fn readme_is_short_and_opens_with_the_two_commands() {
    let readme = read("README.md");
    assert!(
        readme.len() < README_MAX_BYTES,
        "README.md is {} bytes; keep it under {README_MAX_BYTES} and move reference to docs/",
        readme.len()
    );
    let mut lines = readme.lines();
    assert_eq!(lines.next(), Some("# Reforest swarm"));
    assert_eq!(lines.next(), Some(""));
    assert_eq!(
        lines.next(),
        Some("```sh"),
        "the README opens with the commands"
    );
    let command = |line: Option<&str>| {
        let line = line.expect("a command line");
        line.split('#').next().unwrap_or("").trim().to_string()
    };
    let sitl = command(lines.next());
    let test = command(lines.next());
    assert_eq!(lines.next(), Some("```"), "two commands, then the prose");
    assert_eq!(
        sitl, "cargo run --release -- sitl",
        "the first command flies"
    );
    assert_eq!(test, "cargo test --workspace", "the second command tests");

    // CI runs the README's test command (with --locked): the two must not drift apart.
    let ci = read(".ci/run");
    assert!(
        ci.lines()
            .map(str::trim)
            .any(|l| l == test || l.starts_with(&format!("{test} "))),
        ".ci/run should run the README's test command `{test}`"
    );

    for page in PAGES {
        assert!(
            readme.contains(&format!("](docs/{page})")),
            "README.md should link docs/{page}"
        );
        let index = read("docs/README.md");
        assert!(
            index.contains(&format!("]({page})")),
            "docs/README.md should link {page}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Links

/// Relative link targets of a markdown page: `[text](target)` and HTML `src="target"` /
/// `href="target"`, outside fenced code; web and mail addresses are left out.
fn relative_links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in prose_lines(text) {
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            rest = &rest[i + 2..];
            let end = rest.find(')').unwrap_or(rest.len());
            out.push(
                rest[..end]
                    .split_whitespace()
                    .next()
                    .unwrap_or("")
                    .to_string(),
            );
            rest = &rest[end..];
        }
        for attr in ["src=\"", "href=\""] {
            let mut rest = line;
            while let Some(i) = rest.find(attr) {
                rest = &rest[i + attr.len()..];
                let end = rest.find('"').unwrap_or(rest.len());
                out.push(rest[..end].to_string());
                rest = &rest[end..];
            }
        }
    }
    out.retain(|l| !(l.starts_with("http://") || l.starts_with("https://") || l.contains(':')));
    out
}

/// GitHub's anchor for a heading: lower case, letters, digits, `-` and `_` kept, spaces as `-`.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn anchors(text: &str) -> Vec<String> {
    prose_lines(text)
        .into_iter()
        .filter(|l| l.starts_with('#'))
        .map(|l| slug(l.trim_start_matches('#')))
        .collect()
}

#[test]
fn every_relative_link_points_to_an_existing_file() {
    let mut checked = 0;
    for (page, text) in markdown_files() {
        let dir = root().join(&page);
        let dir = dir.parent().expect("a page has a folder");
        for link in relative_links(&text) {
            let (path, fragment) = link.split_once('#').unwrap_or((link.as_str(), ""));
            let target = if path.is_empty() {
                root().join(&page)
            } else {
                dir.join(path)
            };
            assert!(
                target.exists(),
                "{page}: the link `{link}` points to {}, which does not exist",
                target.display()
            );
            if !fragment.is_empty() {
                assert!(
                    target.extension().is_some_and(|e| e == "md"),
                    "{page}: `{link}`: anchors only into markdown pages"
                );
                let target_text = std::fs::read_to_string(&target).expect("readable");
                assert!(
                    anchors(&target_text).iter().any(|a| a == fragment),
                    "{page}: `{link}`: no heading with the anchor `#{fragment}` in {}",
                    target.display()
                );
            }
            checked += 1;
        }
    }
    assert!(
        checked >= 20,
        "only {checked} links found: the parser lost them"
    );
}

// ---------------------------------------------------------------------------------------------
// Constants in the source

/// Every `.rs` file under `dir` (relative to the root), recursively.
/// The file under sim/src that declares the table `declaration` and the table's text, from
/// the declaration to its closing `];`.
fn source_table(declaration: &str) -> (PathBuf, String) {
    let (path, text) = sources("sim/src")
        .into_iter()
        .find(|(_, t)| t.contains(declaration))
        .unwrap_or_else(|| panic!("`{declaration}` is somewhere under sim/src"));
    let table = &text[text.find(declaration).expect("found")..];
    let table = &table[..table.find("];").expect("the table ends")];
    (path.clone(), table.to_string())
}

fn sources(dir: &str) -> Vec<(PathBuf, String)> {
    fn walk(dir: &Path, out: &mut Vec<(PathBuf, String)>) {
        let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for entry in entries {
            let path = entry.expect("a directory entry").path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).expect("readable");
                out.push((path, text));
            }
        }
    }
    let mut out = Vec::new();
    walk(&root().join(dir), &mut out);
    out
}

/// Where the constants the docs quote live (a constant may move between these).
const SOURCE_DIRS: [&str; 3] = ["sim/src", "bridge/src", "agent/src"];

/// The text after `=` of every `const NAME: T = ...;` under the source folders, whitespace
/// squashed: a constant may move between modules and crates; its name and value are what
/// the docs quote.
fn definitions(name: &str) -> Vec<(PathBuf, String)> {
    let needle = format!("const {name}:");
    let mut found = Vec::new();
    for (path, text) in SOURCE_DIRS.iter().flat_map(|d| sources(d)) {
        let mut from = 0;
        while let Some(i) = text[from..].find(&needle) {
            let at = from + i;
            from = at + needle.len();
            if !(at == 0 || text[..at].ends_with(char::is_whitespace)) {
                continue;
            }
            let rest = &text[from..];
            let (Some(eq), Some(semi)) = (rest.find('='), rest.find(';')) else {
                continue;
            };
            found.push((path.clone(), squash(&rest[eq + 1..semi])));
        }
    }
    found
}

fn parse_number(literal: &str) -> Option<f64> {
    literal.trim().replace('_', "").parse().ok()
}

fn number(literal: &str, what: &str) -> f64 {
    parse_number(literal).unwrap_or_else(|| panic!("{what} = `{literal}` is not a plain number"))
}

/// A numeric constant: the value of its definitions that are plain numbers (the others, such
/// as `medium::RANGE_M as f32`, refer to one of those); they must agree.
fn constant(name: &str) -> f64 {
    let defs = definitions(name);
    let values: Vec<(&PathBuf, f64)> = defs
        .iter()
        .filter_map(|(path, text)| parse_number(text).map(|v| (path, v)))
        .collect();
    assert!(
        !values.is_empty(),
        "no `const {name}` with a plain number under {SOURCE_DIRS:?}, and the docs quote it \
         (rename it there too; definitions found: {defs:?})"
    );
    assert!(
        values.iter().all(|(_, v)| *v == values[0].1),
        "`const {name}` has different values: {values:?}"
    );
    values[0].1
}

/// The one definition of a constant that is not a plain number (a tuple).
fn constant_text(name: &str) -> String {
    let mut defs = definitions(name);
    assert!(
        defs.len() == 1,
        "`const {name}`: expected one definition under {SOURCE_DIRS:?}, found {defs:?}"
    );
    defs.swap_remove(0).1
}

// ---------------------------------------------------------------------------------------------
// docs/world.md

#[test]
fn world_page_quotes_the_scenario_defaults() {
    let c = ScenarioConfig::default();
    let d = &c.drones;
    let page = "docs/world.md";
    let world = read(page);
    for phrase in [
        format!(
            "scales to {} m/s, {} deg/s and {} m/s",
            d.max_forward_m_s, d.max_yaw_rate_deg_s, d.max_climb_m_s
        ),
        format!(
            "at {} Hz ({} physics steps per {} s decision)",
            d.physics_hz,
            c.substeps(),
            d.decision_dt_s
        ),
        format!("Ceiling {} m above ground", d.ceiling_agl_m),
        format!("Touching ground faster than {} m/s", d.crash_speed_m_s),
        format!(
            "at most {} nearest drones within {} m",
            c.radio.neighbours, c.radio.range_m
        ),
        format!("(`episode.respawn = {}`)", c.episode.respawn),
    ] {
        quotes(page, &world, &phrase);
    }

    // The scenario file on the page is the defaults (the seed aside) and names every field.
    let block = fenced_block(&world, "toml");
    let parsed = ScenarioConfig::from_toml(&block).expect("the page's scenario file parses");
    let mut expected = c.clone();
    expected.world.seed = parsed.world.seed;
    assert_eq!(
        parsed, expected,
        "{page}: the scenario file shows the defaults"
    );
    let fields = serde_json::to_value(&c).expect("serialises");
    for (section, table) in fields.as_object().expect("sections") {
        assert!(
            block.contains(&format!("[{section}]")),
            "{page}: [{section}]"
        );
        for key in table.as_object().expect("fields").keys() {
            assert!(
                block.lines().any(|l| l.starts_with(&format!("{key} ="))),
                "{page}: the scenario file should show `{section}.{key}`"
            );
        }
    }

    // The README's and the results page's swarm and episode.
    let readme = read("README.md");
    quotes(
        "README.md",
        &readme,
        &format!("({} drones, one agent process each)", d.count),
    );
    let episode_s = (c.episode.steps as f64 * d.decision_dt_s).round();
    quotes(
        "docs/results.md",
        &read("docs/results.md"),
        &format!(
            "An episode is {} decision steps ({episode_s} s) of a {}-drone swarm",
            c.episode.steps, d.count
        ),
    );
}

#[test]
fn world_page_quotes_the_world_constants() {
    let c = ScenarioConfig::default();
    let page = "docs/world.md";
    let world = read(page);

    let map = constant("MAP_SIZE_M");
    let cell = c.world.cell_m;
    let relief = constant("MAX_RELIEF_M");
    let (band_lo, band_hi) = {
        let text = constant_text("TREE_BAND");
        let inner = text.trim_start_matches('(').trim_end_matches(')');
        let (a, b) = inner.split_once(',').expect("TREE_BAND is a pair");
        (number(a, "TREE_BAND.0"), number(b, "TREE_BAND.1"))
    };
    let near = constant("VALUE_NEAR_M");
    let far = constant("VALUE_FAR_M");
    let clearance = constant("STATION_TREE_CLEARANCE_M");
    let full = constant("BATTERY_FULL_UNITS");
    let with_seed = constant("DRAIN_WITH_SEED");
    let without = constant("DRAIN_WITHOUT_SEED");
    let (units_with, units_without) = ((with_seed * full).round(), (without * full).round());
    let base = constant("DROP_BASE_REWARD");
    let bonus = constant("DROP_DISTANCE_BONUS");
    let px = constant("CAMERA_PX");
    for phrase in [
        format!(
            "{map} m x {map} m on a {cell} m grid ({n} x {n} samples",
            n = (map / cell).round() + 1.0
        ),
        format!(
            "{}-octave fBm Perlin noise (persistence {}, lacunarity {}, {} m base wavelength)",
            constant("OCTAVES"),
            constant("PERSISTENCE"),
            constant("LACUNARITY"),
            constant("BASE_WAVELENGTH_M")
        ),
        format!(
            "sets the relief to `{} d` metres ({relief} m at 10)",
            relief / 10.0
        ),
        format!("weight `{} (d - 1) / 9`", constant("MAX_BOWL_WEIGHT")),
        format!("slope under {} degrees", constant("FERTILE_MAX_SLOPE_DEG")),
        format!("jittered {} m grid", constant("TREE_GRID_M")),
        format!(
            "height band {} %..{} %",
            (band_lo * 100.0).round(),
            (band_hi * 100.0).round()
        ),
        format!("A {} m bucket grid", constant("BUCKET_M")),
        format!(
            "1 at {near} m from the nearest tree, falling linearly to 0 at {far} m; 0 closer than \
             {near} m or farther than {far} m"
        ),
        format!(
            "on a {} m grid within {} m of the map centre, among the points whose {} m-radius pad \
             is flatter than {} degrees and that are at least {clearance} m from every tree",
            constant("GRID_M"),
            constant("MAX_FROM_CENTRE_M"),
            constant("STATION_PAD_RADIUS_M"),
            constant("STATION_MAX_SLOPE_DEG")
        ),
        format!("{clearance} m is beyond the {far} m where a drop is worth anything"),
        format!("landed on a {} m ring", constant("SPAWN_RING_M")),
        format!(
            "within {} m of the pad centre and at most {} m above ground is serviced",
            constant("STATION_SERVICE_RADIUS_M"),
            constant("STATION_SERVICE_MAX_AGL_M")
        ),
        format!(
            "{} degree lean limit, thrust-to-weight {}",
            constant("TAN_MAX_TILT").atan().to_degrees().round(),
            constant("THRUST_TO_WEIGHT")
        ),
        format!(
            "geofence {} m inside the map edge",
            constant("FENCE_MARGIN_M")
        ),
        format!(
            "{full} = full; {units_with} units ({with_seed}) a step with a seed, {units_without} \
             ({without}) without, so a battery lasts exactly {} steps with a seed and {} without",
            full / units_with,
            full / units_without
        ),
        format!("forced down at {} m/s", constant("FORCED_DESCENT_M_S")),
        format!(
            "`f(d) ({base} + {bonus} min(s / {} m, 1))`",
            constant("BONUS_FULL_DISTANCE_M")
        ),
        format!(
            "(at most {}, of which {bonus} is the paper's distance bonus)",
            base + bonus
        ),
        format!(
            "totals exactly +{} on arrival",
            constant("RETURN_REWARD_TOTAL")
        ),
        format!(
            "{px} x {px} grey, {} degree field of view",
            constant("CAMERA_FOV_DEG")
        ),
        format!(
            "Canopy is dark ({:.2}), grass mid ({:.2}), bare ground light ({:.2})",
            constant("GREY_CANOPY"),
            constant("GREY_FERTILE"),
            constant("GREY_BARE")
        ),
    ] {
        quotes(page, &world, &phrase);
    }

    // The metric definitions on the results page use the same world.
    let results = read("docs/results.md");
    for phrase in [
        format!(
            "on a {} m grid (a cell counts once its centre was inside a camera footprint, sampled \
             every {} s)",
            constant("COVERAGE_CELL_M"),
            constant("COVERAGE_EVERY_STEPS") * c.drones.decision_dt_s
        ),
        format!("share of the {} km2 map", map * map / 1e6),
        format!("battery drain (-{with_seed} a step with a seed, -{without} without)"),
        format!("within {near}-{far} m of the nearest tree"),
        format!("touch-downs faster than {} m/s", c.drones.crash_speed_m_s),
    ] {
        quotes("docs/results.md", &results, &phrase);
    }
}

// ---------------------------------------------------------------------------------------------
// docs/flight-stack.md and docs/agent.md

/// The vehicle's parameter table: (name, default) of every entry of `DEFAULTS`.
fn vehicle_params() -> Vec<(String, f64)> {
    let (path, table) = source_table("pub const DEFAULTS: &[Param]");
    let mut out = Vec::new();
    for entry in table.split("p(").skip(1) {
        let entry = entry.trim_start();
        let Some(name) = entry.strip_prefix('"').and_then(|e| e.split('"').next()) else {
            continue;
        };
        let after = &entry[name.len() + 2..];
        let value = after
            .trim_start_matches([',', ' ', '\n'])
            .split(',')
            .next()
            .expect("a value");
        out.push((
            name.to_string(),
            number(value, &format!("{}: {name}", path.display())),
        ));
    }
    assert!(
        out.len() >= 10,
        "parsed only {out:?} from {}",
        path.display()
    );
    out
}

#[test]
fn flight_stack_page_lists_the_vehicles_parameters_and_streams() {
    let page = "docs/flight-stack.md";
    let text = read(page);
    let flat = squash(&text);

    // Every parameter that takes effect, and no other.
    let params = vehicle_params();
    let list = flat
        .split_once("that take effect: ")
        .expect("the parameter list")
        .1;
    let list = &list[..list.find('.').expect("the list ends with a full stop")];
    let listed: Vec<&str> = list.split(',').map(str::trim).collect();
    let names: Vec<&str> = params.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(listed, names, "{page}: the parameters, in table order");

    // The defaults the page quotes.
    let value = |name: &str| {
        params
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no parameter {name}"))
            .1
    };
    for phrase in [
        format!("after GUID_TIMEOUT ({} s)", value("GUID_TIMEOUT")),
        format!("FS_GCS_TIMEOUT ({} s)", value("FS_GCS_TIMEOUT")),
        format!(
            "BATT_LOW_MAH ({} of {} mAh)",
            value("BATT_LOW_MAH"),
            value("BATT_CAPACITY")
        ),
        format!("BATT_FS_LOW_ACT ({} = RTL", value("BATT_FS_LOW_ACT")),
        format!(
            "forces the drone down at {} m/s",
            constant("FORCED_DESCENT_M_S")
        ),
    ] {
        quotes(page, &text, &phrase);
    }

    // Every default stream at the rate the vehicle sends it.
    let (path, table) = source_table("const STREAMS:");
    let groups: Vec<&str> = flat
        .split_once("Streams (defaults): ")
        .expect("the stream list")
        .1
        .split(". ")
        .next()
        .expect("a sentence")
        .split("; ")
        .collect();
    let mut checked = 0;
    for line in table.lines().filter(|l| l.contains("Some(")) {
        let interval = line.split("Some(").nth(1).and_then(|r| r.split(')').next());
        // `(SYS_STATUS_DATA::ID, Some(..))` or `(1, Some(..)), // SYS_STATUS`
        let name = match line.split_once("_DATA::ID") {
            Some((before, _)) => before.trim().strip_prefix('('),
            None => line
                .split("//")
                .nth(1)
                .and_then(|c| c.split_whitespace().next()),
        };
        let (Some(interval), Some(name)) = (interval, name) else {
            panic!("cannot read the stream line `{line}` of {}", path.display());
        };
        let hz = 1e6 / number(interval, name);
        let group = groups
            .iter()
            .find(|g| g.split([',', ' ']).any(|w| w == name))
            .unwrap_or_else(|| panic!("{page}: the default stream {name} is not listed"));
        assert!(
            group.contains(&format!(" at {hz} Hz")),
            "{page}: {name} streams at {hz} Hz, the page says `{group}`"
        );
        checked += 1;
    }
    assert!(checked >= 10, "read only {checked} streams");
}

#[test]
fn agent_page_quotes_the_observation_and_the_radio() {
    let page = "docs/agent.md";
    let text = read(page);
    let features = constant("FRAME_FEATURES");
    let px = constant("CAMERA_PX");
    for phrase in [
        format!(
            "{features} features a frame (height above ground / {} m; position / {} m;",
            constant("HEIGHT_SCALE_M"),
            constant("POSITION_SCALE_M")
        ),
        format!(
            "4 = camera `[B,1,{px},{px}]`, 2 = vector `[B,{}]`",
            features * constant("STACK")
        ),
        format!(
            "the memories of the {} nearest senders within {} m",
            constant("NEIGHBOURS"),
            constant("RANGE_M")
        ),
        format!("HOME_POSITION at {} Hz", 1e6 / constant("HOME_INTERVAL_US")),
    ] {
        quotes(page, &text, &phrase);
    }
}

// ---------------------------------------------------------------------------------------------
// The evaluation tables against models/eval_*.json

/// A markdown table: header cells, then rows of cells.
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

fn cells(line: &str) -> Vec<String> {
    let line = line.trim().trim_start_matches('|').trim_end_matches('|');
    line.split('|')
        .map(|c| c.trim().replace("**", ""))
        .collect()
}

fn tables(text: &str) -> Vec<Table> {
    let mut out = Vec::new();
    let mut lines = prose_lines(text).into_iter().peekable();
    while let Some(line) = lines.next() {
        if !line.starts_with('|') {
            continue;
        }
        let header = cells(line);
        let mut rows = Vec::new();
        while let Some(next) = lines.next_if(|l| l.starts_with('|')) {
            if !next.starts_with("|---") {
                rows.push(cells(next));
            }
        }
        out.push(Table { header, rows });
    }
    out
}

/// The bundled result a table quotes, by its first header cell.
fn eval_file(first_header: &str) -> Option<String> {
    if first_header == "experiment" || first_header == "seed 111" {
        return Some("eval_seed111.json".into());
    }
    let range = first_header
        .split("seeds ")
        .nth(1)?
        .split(|c: char| c.is_whitespace() || c == ',')
        .next()?;
    let comms_off = if first_header.contains("radio off") {
        "_comms_off"
    } else {
        ""
    };
    Some(format!("eval_seeds{range}{comms_off}.json"))
}

fn policy(label: &str) -> Option<&'static str> {
    Some(match label {
        "scripted baseline" => "scripted",
        "random" => "random",
        "MA 0" => "ma_0",
        "MA 0-99" => "ma_0-99",
        "MAC 0" => "mac_0",
        "MAC 0-99" => "mac_0-99",
        _ => return None,
    })
}

/// What a column or row of the tables quotes: a metric of `per_episode`, or the paired
/// comparison with the baseline; `None` for the paper's own figures.
enum Quoted {
    Metric(&'static str),
    Paired(&'static str),
    Paper,
}

fn quoted(label: &str) -> Quoted {
    if label.starts_with("paper:") {
        return Quoted::Paper;
    }
    Quoted::Metric(match label {
        "distance reward" => "distance reward",
        "tree drop count" => "tree drop count",
        "cumulative reward" => "cumulative reward",
        "tree-drop reward" => "tree drop reward",
        "paying drops" => "paying drops",
        "out of energy" => "out of energy",
        "recharges" => "recharges",
        "crashes" => "crashes",
        "mean drop distance to a tree (m)" => "mean drop distance to tree (m)",
        "drops inside 2.5-75 m" => "drops inside 2.5-75 m (share)",
        "explored area (km²)" => "explored area (km2)",
        "explored share of the map" => "explored area (share of map)",
        "cumulative reward, paired with the baseline" => {
            return Quoted::Paired("cumulative reward");
        }
        _ => panic!("a results table quotes `{label}`: teach tests/docs.rs which figure it is"),
    })
}

/// Asserts that the printed `shown` is `actual` rounded to the digits shown.
fn same_figure(shown: &str, actual: f64, what: &str) {
    let value = number(shown, what);
    let decimals = shown.split_once('.').map_or(0, |(_, d)| d.len());
    let half_step = 0.5 * 10f64.powi(-(decimals as i32));
    assert!(
        (value - actual).abs() <= half_step + 1e-9,
        "{what}: the page says {shown}, the bundled result is {actual}"
    );
}

/// Checks one cell: `M`, `M ± S`, or (paired) `M ± SE (K of N)`.
fn check_cell(cell: &str, policy: &Value, quoted: &Quoted, what: &str) {
    if cell.is_empty() {
        return;
    }
    let (figures, better) = match cell.split_once(" (") {
        Some((f, b)) => (f, Some(b.trim_end_matches(')'))),
        None => (cell, None),
    };
    let (mean, spread) = match figures.split_once(" ± ") {
        Some((m, s)) => (m, Some(s)),
        None => (figures, None),
    };
    let get = |v: &Value, key: &str| {
        v[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{what}: no `{key}` in the bundled result"))
    };
    match quoted {
        Quoted::Paper => {}
        Quoted::Metric(key) => {
            let m = &policy["per_episode"][*key];
            same_figure(mean, get(m, "mean"), what);
            if let Some(s) = spread {
                same_figure(s, get(m, "std"), &format!("{what} (std)"));
            }
            assert!(better.is_none(), "{what}: `{cell}`");
        }
        Quoted::Paired(key) => {
            let p = &policy["vs_baseline"]["paired_over_seeds"][*key];
            same_figure(mean, get(p, "mean"), what);
            same_figure(
                spread.expect("paired: mean ± standard error"),
                get(p, "se"),
                &format!("{what} (standard error)"),
            );
            let better = better.expect("paired: (K of N)");
            assert_eq!(
                better,
                format!("{} of {}", get(p, "seeds_better"), get(p, "seeds")),
                "{what}: worlds where it scored more"
            );
        }
    }
}

fn bundled_policy(file: &str, model: &str) -> Value {
    let text = read(&format!("models/{file}"));
    let all: Value = serde_json::from_str(&text).expect("the bundled result is JSON");
    all["policies"]
        .as_array()
        .expect("policies")
        .iter()
        .find(|p| p["model"] == model)
        .unwrap_or_else(|| panic!("models/{file} has no `{model}`"))
        .clone()
}

/// Checks every evaluation table of a page; returns how many it checked.
fn check_eval_tables(page: &str) -> usize {
    let mut checked = 0;
    for table in tables(&read(page)) {
        let Some(file) = table.header.first().and_then(|h| eval_file(h)) else {
            continue;
        };
        let by_columns = table.header[1..].iter().all(|h| policy(h).is_some());
        for row in &table.rows {
            for (k, cell) in row.iter().enumerate().skip(1) {
                let (model, label) = if by_columns {
                    (policy(&table.header[k]), row[0].as_str())
                } else {
                    (policy(&row[0]), table.header[k].as_str())
                };
                let model = model.unwrap_or_else(|| {
                    panic!(
                        "{page}, table `{}`: `{}` is no policy",
                        table.header[0], row[0]
                    )
                });
                let what = format!("{page}, table `{}`, {model}, {label}", table.header[0]);
                check_cell(cell, &bundled_policy(&file, model), &quoted(label), &what);
            }
        }
        checked += 1;
    }
    checked
}

#[test]
fn results_tables_match_the_bundled_evaluations() {
    assert_eq!(check_eval_tables("README.md"), 1, "the paper's table");
    assert_eq!(
        check_eval_tables("docs/results.md"),
        5,
        "seed 111's other metrics, the test worlds with the radio on and off, two validation sets"
    );

    // The table of training runs: the bundled ones' test-world column is the bundled result.
    let tables = tables(&read("docs/results.md"));
    let runs = tables
        .iter()
        .find(|t| t.header[0].starts_with("run ("))
        .expect("the table of training runs");
    let last = runs.header.len() - 1;
    assert_eq!(runs.header[last], "70 test worlds");
    let mut bundled = 0;
    for row in &runs.rows {
        let model = if row[0] == "scripted baseline" {
            "scripted"
        } else if row[0].contains("(bundled)") {
            row[0]
                .split('`')
                .nth(1)
                .and_then(|s| s.split(' ').next())
                .expect("`model`")
        } else {
            continue;
        };
        let result = bundled_policy("eval_seeds242-311.json", model);
        let actual = result["per_episode"]["cumulative reward"]["mean"]
            .as_f64()
            .expect("a mean");
        same_figure(&row[last], actual, &format!("runs table, {}", row[0]));
        bundled += 1;
    }
    assert_eq!(bundled, 5, "the baseline and the four bundled runs");

    // The protocol the README states is the bundled result's.
    let p = bundled_policy("eval_seed111.json", "random");
    let get = |k: &str| p[k].as_u64().unwrap_or_else(|| panic!("`{k}`"));
    let agent_steps = (get("steps") * get("drones")) as f64;
    quotes(
        "README.md",
        &read("README.md"),
        &format!(
            "{} runs x {agent_steps:e} agent-steps ({} episodes of {} steps with {} drones)",
            get("runs"),
            get("steps") / get("episode_steps"),
            get("episode_steps"),
            get("drones")
        ),
    );
}

// ---------------------------------------------------------------------------------------------
// docs/training.md against the model cards

/// `n` with a comma every three digits, as the pages print it.
fn thousands(n: u64) -> String {
    if n < 1000 {
        n.to_string()
    } else {
        format!("{},{:03}", thousands(n / 1000), n % 1000)
    }
}

#[test]
fn training_throughput_is_the_model_cards() {
    let training = read("docs/training.md");
    let results = read("docs/results.md");
    let mut rates = Vec::new();
    for name in ["ma_0", "ma_0-99", "mac_0", "mac_0-99"] {
        let card: Value =
            serde_json::from_str(&read(&format!("models/{name}.card.json"))).expect("JSON");
        let rate = card["agent_steps_per_s"]
            .as_u64()
            .expect("agent_steps_per_s");
        quotes(
            "docs/training.md",
            &training,
            &format!("{} `{name}`", thousands(rate)),
        );
        rates.push(rate);
    }
    let (lo, hi) = (
        *rates.iter().min().expect("four"),
        *rates.iter().max().expect("four"),
    );
    let hundreds = |n: u64| thousands((n + 50) / 100 * 100);
    quotes(
        "docs/training.md",
        &training,
        &format!(
            "{}-{} agent-steps/s over the invocation each card records",
            hundreds(lo),
            hundreds(hi)
        ),
    );
    quotes(
        "docs/results.md",
        &results,
        &format!(
            "{:.1}-{:.1}k agent-steps/s on the four cards",
            lo as f64 / 1000.0,
            hi as f64 / 1000.0
        ),
    );
}
