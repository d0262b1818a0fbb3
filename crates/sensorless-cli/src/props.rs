//! The configuration under attack: every key a file can hold ([`KEYS`]) given NaN, infinities, huge,
//! tiny, negative and zero numbers, values of the wrong type, a duplicate, an unknown neighbour, or left
//! out; first each key with each such value, then random combinations of several.
//!
//! For every file: validation neither panics nor runs away (each case has a time limit); a rejection
//! names the key the user wrote (or one it depends on), with its line; an accepted file runs (its
//! scenario cut short, as a test-only override), and its effective configuration, read back, validates
//! to the same values.

use crate::config::{self, Config, Validated, lookup};
use crate::keys::{self, KEYS, Rule};
use crate::source::ConfigError;
use proptest::prelude::*;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Longest a case may take, validation and short run together (they take milliseconds).
const CASE_LIMIT: Duration = Duration::from_secs(20);
/// Simulated time of the run of an accepted file: the pulse test and some closed loop.
const RUN_CAP: f64 = 0.03;

/// A file as lines: `(section, key, value)` per key of [`KEYS`], in their order.
#[derive(Debug, Clone)]
struct Doc {
    lines: Vec<(String, String, String)>,
    /// Lines before the first table (a section given as a plain value).
    top: Vec<String>,
}

/// The built-in configuration with every key written out.
fn base() -> Doc {
    let effective = Config::default().validate().expect("the built-in configuration is valid").effective;
    let table = toml::Table::try_from(&effective).unwrap();
    let lines = KEYS
        .iter()
        .map(|k| {
            let (section, key) = k.name.rsplit_once('.').unwrap();
            let value = lookup(&table, k.name).unwrap_or_else(|| panic!("{} is not printed", k.name));
            (section.to_string(), key.to_string(), value.to_string())
        })
        .collect();
    Doc { lines, top: Vec::new() }
}

impl Doc {
    fn text(&self) -> String {
        let mut s = self.top.join("\n") + "\n";
        let mut section = "";
        for (sec, key, value) in &self.lines {
            if sec != section {
                s.push_str(&format!("\n[{sec}]\n"));
                section = sec;
            }
            s.push_str(&format!("{key} = {value}\n"));
        }
        s
    }

    fn position(&self, name: &str) -> Option<usize> {
        self.lines.iter().position(|(s, k, _)| format!("{s}.{k}") == name)
    }
}

/// What a case does to the key it attacks.
#[derive(Debug, Clone)]
enum Attack {
    Value(String),
    Duplicate,
    Missing,
    /// A key next to it that no file can hold.
    Unknown,
    /// Its whole section replaced by this plain value.
    Section(String),
}

/// Applies `attack` to key number `k`; the names the error may give.
fn apply(doc: &mut Doc, k: usize, attack: &Attack) -> Vec<String> {
    let name = KEYS[k].name;
    let Some(i) = doc.position(name) else { return Vec::new() };
    let section = doc.lines[i].0.clone();
    match attack {
        Attack::Value(v) => doc.lines[i].2 = v.clone(),
        Attack::Duplicate => {
            let line = doc.lines[i].clone();
            doc.lines.insert(i + 1, line);
        }
        Attack::Missing => {
            doc.lines.remove(i);
        }
        Attack::Unknown => {
            doc.lines.insert(i + 1, (section.clone(), "no_such_key".into(), "1.0".into()));
            return vec![format!("{section}.no_such_key")];
        }
        Attack::Section(v) => {
            let top = section.split('.').next().unwrap().to_string();
            doc.lines.retain(|(s, _, _)| s != &top && !s.starts_with(&format!("{top}.")));
            doc.top.push(format!("{top} = {v}"));
            return vec![top];
        }
    }
    vec![name.to_string()]
}

/// Numbers and values of other types that no key should take quietly.
fn hostile() -> Vec<String> {
    let mut v: Vec<String> = [
        "nan",
        "-nan",
        "inf",
        "-inf",
        "1e300",
        "-1e300",
        "1e-300",
        "-1",
        "-1.0",
        "0",
        "0.0",
        "-0.0",
        "1",
        "9223372036854775807",
        "-9223372036854775808",
        "\"x\"",
        "\"\"",
        "\"Paper\"",
        "\"opposite_pairs\"",
        "\"wrong_polarity\"",
        "true",
        "[]",
        "[1.0, 2.0]",
        "{ a = 1.0 }",
        "1979-05-27",
        "[[0.0]]",
        "[[0.0, 1.0, 2.0, 3.0]]",
        "[[nan, 1.0]]",
        "[[0.0, inf]]",
        "[[-1.0, 1.0]]",
        "[[0.0, 1e300]]",
        "[[\"a\", 1.0]]",
        "[[0.5, 1.0], [0.1, 1.0]]",
        "[[0.0, 1.0, -1.0]]",
    ]
    .map(String::from)
    .to_vec();
    v.push(format!("[{}]", vec!["[0.0, 1.0]"; 1001].join(", ")));
    v
}

/// The outcome of one file.
#[derive(Debug)]
enum Outcome {
    Rejected(ConfigError),
    /// Accepted, and it ran.
    Ran,
}

/// Validates `text` and, when accepted, runs it cut short and reads its effective configuration back;
/// on a thread, so that a panic or a runaway case fails the test instead of ending or stalling it.
fn check(text: String) -> Result<Outcome, String> {
    let (tx, rx) = mpsc::channel();
    let started = Instant::now();
    std::thread::spawn(move || {
        let _ = tx.send(judge(&text));
    });
    match rx.recv_timeout(CASE_LIMIT) {
        Ok(r) => r,
        Err(mpsc::RecvTimeoutError::Timeout) => Err(format!("still running after {:?}", started.elapsed())),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err("panicked (see above)".into()),
    }
}

fn judge(text: &str) -> Result<Outcome, String> {
    let v: Validated = match config::load(Some(text), |_, _| {}) {
        Ok(v) => v,
        Err(e) => return Ok(Outcome::Rejected(e)),
    };
    let short = sensorless_sim::Scenario { duration: v.scenario.duration.min(RUN_CAP), ..v.scenario.clone() };
    let trace =
        sensorless_sim::run(&v.drive, &short).map_err(|e| format!("accepted but does not run: {e}"))?;
    let json =
        serde_json::to_string(&crate::run::summary(&v, &trace)).map_err(|e| format!("summary: {e}"))?;
    // The outputs too, staged and dropped (a staging directory removes itself unless committed).
    static CASE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = CASE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let out = std::env::temp_dir().join(format!("sensorless-props-{}-{n}", std::process::id()));
    let staging = crate::output::Staging::new(&out, crate::run::FILES)?;
    crate::run::write_data(&staging, &trace, &json)?;
    // The figure's drawing as SVG only: the same code draws the PNG, whose encoding does not depend
    // on the data and would cost a tenth of a second per case.
    crate::figures::svg(&crate::run::figure(&v, &trace))?;
    let printed = toml::to_string(&v.effective).map_err(|e| format!("effective configuration: {e}"))?;
    let again =
        config::load(Some(&printed), |_, _| {}).map_err(|e| format!("`config` output rejected: {e}"))?;
    if again.effective != v.effective || again.drive != v.drive || again.scenario != v.scenario {
        return Err(format!("`config` output reads back to other values:\n{printed}"));
    }
    Ok(Outcome::Ran)
}

/// Whether `e` names one of the attacked `names`: the key itself, an entry of it, its section, or a
/// key its rejected value depends on.
fn names_an_attacked_key(e: &ConfigError, names: &[String]) -> bool {
    let given: Vec<&str> = std::iter::once(e.key.as_str()).chain(e.also.iter().map(String::as_str)).collect();
    names.iter().any(|n| {
        given.iter().any(|g| g == n || g.strip_prefix(n.as_str()).is_some_and(|r| r.starts_with('[')))
    })
}

/// Runs one attacked file and checks the properties; the error says what failed.
fn case(attacks: &[(usize, Attack)]) -> Result<bool, String> {
    let mut doc = base();
    let mut names = Vec::new();
    for (k, a) in attacks {
        names.extend(apply(&mut doc, *k, a));
    }
    let text = doc.text();
    match check(text.clone()).map_err(|e| format!("{attacks:?}: {e}\n{text}"))? {
        Outcome::Ran => Ok(true),
        Outcome::Rejected(e) => {
            let known = e.key.is_empty() || keys::is_file_key(&e.key) || names.contains(&e.key);
            let located = e.origin.as_deref().is_some_and(|o| o.starts_with("line "));
            if !known || !located || !names_an_attacked_key(&e, &names) {
                return Err(format!("{attacks:?}: the rejection does not name the key and its line: {e}"));
            }
            Ok(false)
        }
    }
}

#[test]
fn every_key_against_every_attack() {
    let started = Instant::now();
    let (mut accepted, mut rejected) = (0, 0);
    for k in 0..KEYS.len() {
        let mut attacks: Vec<Attack> = hostile().into_iter().map(Attack::Value).collect();
        attacks.extend([Attack::Duplicate, Attack::Missing, Attack::Unknown, Attack::Section("3".into())]);
        for a in attacks {
            match case(&[(k, a)]) {
                Ok(true) => accepted += 1,
                Ok(false) => rejected += 1,
                Err(e) => panic!("{e}"),
            }
        }
    }
    eprintln!(
        "{} keys: {accepted} files accepted and run, {rejected} rejected, in {:?}",
        KEYS.len(),
        started.elapsed()
    );
    // A value of the wrong type is refused by every key; that some files run shows the runs are tested.
    assert!(accepted > 100 && rejected > 20 * KEYS.len());
}

/// A number as TOML writes it.
fn toml_number(x: f64) -> String {
    match x {
        x if x.is_nan() => "nan".into(),
        x if x.is_infinite() => if x > 0.0 { "inf" } else { "-inf" }.into(),
        x => format!("{x:?}"),
    }
}

fn attack() -> impl Strategy<Value = Attack> {
    let hostile = hostile();
    prop_oneof![
        4 => (0..hostile.len()).prop_map(move |i| Attack::Value(hostile[i].clone())),
        4 => any::<f64>().prop_map(|x| Attack::Value(toml_number(x))),
        2 => (-1e4f64..1e4).prop_map(|x| Attack::Value(toml_number(x))),
        2 => any::<i64>().prop_map(|i| Attack::Value(i.to_string())),
        1 => Just(Attack::Duplicate),
        1 => Just(Attack::Missing),
        1 => Just(Attack::Unknown),
    ]
}

/// Keys whose rule takes numbers, for values near and past their limits.
fn near_limits() -> impl Strategy<Value = (usize, Attack)> {
    let numeric: Vec<usize> =
        (0..KEYS.len()).filter(|&k| matches!(KEYS[k].rule, Rule::Real { .. } | Rule::Int { .. })).collect();
    (0..numeric.len(), -0.1f64..1.1).prop_map(move |(i, f)| {
        let k = numeric[i];
        let (lo, hi) = match KEYS[k].rule {
            Rule::Real { min, max, .. } => (min, max),
            Rule::Int { min, max } => (min as f64, max as f64),
            _ => unreachable!(),
        };
        // Logarithmic between positive limits, so that 1e-6..1 is covered evenly.
        let x = if lo > 0.0 { lo * (hi / lo).powf(f) } else { lo + (hi - lo) * f };
        let text = match KEYS[k].rule {
            Rule::Int { .. } => (x.round() as i64).to_string(),
            _ => toml_number(x),
        };
        (k, Attack::Value(text))
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn combinations_of_attacks(
        attacks in prop::collection::vec(prop_oneof![1 => (0..KEYS.len(), attack()), 2 => near_limits()], 1..5)
    ) {
        case(&attacks).map_err(TestCaseError::fail)?;
    }
}
/// A combination the proptest above found: a sample time so long that the field-weakening loop's
/// gain exceeds `1/Ts` was named after `controller.field_weakening` alone, not the sample time.
#[test]
fn a_long_sample_time_is_named_where_the_field_weakening_gain_refuses_it() {
    let key = |name: &str| KEYS.iter().position(|k| k.name == name).unwrap();
    let attacks = [
        (key("pulse_test.min_saliency"), Attack::Value("0.49907263797044404".into())),
        (key("control.sampling_period"), Attack::Value("0.067052831296102".into())),
    ];
    assert_eq!(case(&attacks), Ok(false));
}
