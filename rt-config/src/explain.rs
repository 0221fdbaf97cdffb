//! `sonoctl config explain`: every key of a deployment file with its effective value and its
//! meaning. The meanings are the schema's own doc comments (`DocumentedFields`), so the
//! explanation cannot drift from the code that reads the file.

use documented::DocumentedFields;
use serde::Serialize;

use crate::schema::*;

/// One key of the deployment file, explained.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyExplanation {
    /// Dotted key, e.g. `control.force.kp_m_s_per_n`.
    pub key: String,
    /// Its effective value (`null` for an optional key left out).
    pub value: serde_json::Value,
    /// The schema's documentation of the key.
    pub meaning: String,
}

/// Field names (in declaration order, which is the shipped file's order) and their docs of the
/// section at dotted path `section` (`""` for the top).
fn section_fields(section: &str) -> Option<(&'static [&'static str], &'static [&'static str])> {
    fn of<T: DocumentedFields>() -> Option<(&'static [&'static str], &'static [&'static str])> {
        Some((T::FIELD_NAMES, T::FIELD_DOCS))
    }
    match section {
        "" => of::<Config>(),
        "ipc" => of::<Ipc>(),
        "logging" => of::<Logging>(),
        "control" => of::<Control>(),
        "control.realtime" => of::<Realtime>(),
        "control.xy" => of::<Xy>(),
        "control.force" => of::<Force>(),
        "control.phases" => of::<Phases>(),
        "control.settle" => of::<Settle>(),
        "control.ik" => of::<Ik>(),
        "control.hand_guide" => of::<HandGuide>(),
        "arm" => of::<Arm>(),
        "kinematics" => of::<Kinematics>(),
        "safety" => of::<Safety>(),
        "imaging" => of::<Imaging>(),
        "scorer" => of::<Scorer>(),
        "planner" => of::<Planner>(),
        "planner.kernel" => of::<Kernel>(),
        "planner.prior_sigma" => of::<PriorSigma>(),
        _ => None,
    }
}

/// The documentation of `field` in the section at dotted path `section`.
fn field_docs(section: &str, field: &str) -> Option<&'static str> {
    let (names, docs) = section_fields(section)?;
    names.iter().position(|n| *n == field).map(|i| docs[i])
}

fn toml_value(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => format!("{s:?}"),
        serde_json::Value::Array(items) => {
            let items: Vec<_> = items.iter().map(toml_value).collect();
            format!("[{}]", items.join(", "))
        }
        other => other.to_string(),
    }
}

fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn walk(
    section: &str,
    table: &serde_json::Map<String, serde_json::Value>,
    out: &mut Vec<KeyExplanation>,
) {
    // In declaration order where the section is known (a section missing from
    // `section_fields` falls back to sorted order and shows as undocumented).
    let order: Vec<&str> = match section_fields(section) {
        Some((names, _)) => names.to_vec(),
        None => table.keys().map(String::as_str).collect(),
    };
    // Leaves first, then sub-tables, as a TOML file lists them.
    for pass_tables in [false, true] {
        for field in &order {
            let Some(value) = table.get(*field) else {
                continue;
            };
            let key = if section.is_empty() {
                field.to_string()
            } else {
                format!("{section}.{field}")
            };
            match (value, pass_tables) {
                (serde_json::Value::Object(sub), true) => walk(&key, sub, out),
                (serde_json::Value::Object(_), false) | (_, true) => {}
                (leaf, false) => out.push(KeyExplanation {
                    meaning: one_line(field_docs(section, field).unwrap_or("(undocumented)")),
                    value: leaf.clone(),
                    key,
                }),
            }
        }
    }
}

impl KeyExplanation {
    /// The value as TOML writes it; `None` for an optional key left out.
    pub fn toml_value(&self) -> Option<String> {
        (!self.value.is_null()).then(|| toml_value(&self.value))
    }
}

/// Every key of `config` (optional ones included), in file order by section.
pub fn explain(config: &Config) -> Vec<KeyExplanation> {
    let value = serde_json::to_value(config).expect("a Config serializes");
    let serde_json::Value::Object(top) = value else {
        unreachable!("a Config serializes to a table")
    };
    let mut out = Vec::new();
    walk("", &top, &mut out);
    // Computed, not set: each bus's load per cycle, after the [arm] keys it follows from.
    let at = out
        .iter()
        .rposition(|k| k.key.starts_with("arm."))
        .map_or(out.len(), |i| i + 1);
    let loads = config.bus_traffic();
    for (i, (name, traffic)) in config.arm.interfaces.iter().zip(loads).enumerate().rev() {
        out.insert(
            at,
            KeyExplanation {
                key: format!("arm.bus_load_{name}"),
                value: serde_json::json!(format!(
                    "{:.1} % ({:.0} bits per cycle)",
                    traffic.load() * 100.0,
                    traffic.bits_per_cycle()
                )),
                meaning: format!(
                    "computed: the cycle's worst-case load of bus {i} ({} drives{}, SYNC and \
                     heartbeats) at arm.bitrate_bps, worst-case bit stuffing; at most {:.0} %",
                    traffic.drives,
                    if traffic.ft_sensor {
                        ", the F/T sensor"
                    } else {
                        ""
                    },
                    sono_canopen::bus_load::MAX_LOAD * 100.0
                ),
            },
        );
    }
    out
}

/// The documentation of a section (`control.force`), for headings.
pub fn section_docs(section: &str) -> Option<String> {
    let (parent, field) = section.rsplit_once('.').unwrap_or(("", section));
    field_docs(parent, field).map(one_line)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> Config {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/").to_owned() + name;
        Config::load(&path).expect("shipped config loads")
    }

    #[test]
    fn every_key_of_the_shipped_files_is_explained_in_file_order() {
        for name in ["sono.toml", "sono-real-arm.toml"] {
            let keys = explain(&shipped(name));
            for k in &keys {
                assert!(
                    k.meaning != "(undocumented)" && !k.meaning.is_empty(),
                    "{name}: {} has no meaning: add its section to section_fields",
                    k.key
                );
                let section = k.key.rsplit_once('.').map_or("", |(s, _)| s);
                assert!(
                    section.is_empty() || section_docs(section).is_some(),
                    "{}",
                    k.key
                );
            }
            let names: Vec<_> = keys.iter().map(|k| k.key.as_str()).collect();
            assert_eq!(names.first(), Some(&"ipc.namespace"), "{name}");
            let at = |key: &str| names.iter().position(|n| *n == key).expect(key);
            assert!(at("control.rate_hz") < at("control.realtime.priority"));
            assert!(at("control.ik.max_step_rad") < at("arm.bus"));
            assert!(at("planner.seed") < at("planner.kernel.fit"));
        }
        // Each bus's computed load, right after the [arm] keys it follows from.
        let keys = explain(&shipped("sono.toml"));
        let names: Vec<_> = keys.iter().map(|k| k.key.as_str()).collect();
        let at = |key: &str| names.iter().position(|n| *n == key).expect(key);
        assert_eq!(
            at("arm.bus_load_j12"),
            at("arm.quick_stop_decel_rad_s2") + 1
        );
        assert_eq!(at("arm.bus_load_ft"), at("arm.bus_load_j12") + 3);
        let value = keys[at("arm.bus_load_ft")].value.to_string();
        assert!(
            value.contains("33.8 %") && value.contains("338 bits"),
            "{value}"
        );
    }

    #[test]
    fn values_are_the_effective_ones_and_absent_optionals_are_none() {
        let keys = explain(&shipped("sono.toml"));
        let get = |key: &str| keys.iter().find(|k| k.key == key).expect(key);
        assert_eq!(
            get("safety.force_max_n").toml_value().as_deref(),
            Some("20.0")
        );
        assert_eq!(get("arm.bus").toml_value().as_deref(), Some("\"shm\""));
        assert_eq!(
            get("control.realtime.cpus").toml_value().as_deref(),
            Some("[1]")
        );
        assert_eq!(get("ipc.root_dir").toml_value(), None);
        assert!(get("ipc.root_dir").value.is_null());
        assert!(get("safety.force_trip_n").meaning.contains("N"));
    }
}
