//! `--a.b value` command-line overrides applied to the YAML tree before it is typed, so an
//! override is checked exactly like the file (unknown keys, types).

use serde_json::{Map, Value};

use crate::error::{Error, Result};

/// One `key = value` override; `value` is parsed as a YAML scalar or flow collection
/// (`1e-4`, `true`, `[0.9, 0.95]`, `{a: 1}`, `null`, text).
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    pub key: String,
    pub value: String,
}

/// Splits `--a.b value` / `--a.b=value` pairs out of command-line arguments. A flag followed by
/// another flag (or by nothing) means `true`, as StarVLA's launcher does.
pub fn parse_override_args(args: &[String]) -> Result<Vec<Override>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < args.len() {
        let arg = &args[i];
        let Some(flag) = arg.strip_prefix("--") else {
            return Err(Error::config("command line", arg.clone(), "expected `--key value`"));
        };
        if let Some((k, v)) = flag.split_once('=') {
            out.push(Override { key: k.to_string(), value: v.to_string() });
            i += 1;
        } else if i + 1 < args.len() && !args[i + 1].starts_with("--") {
            out.push(Override { key: flag.to_string(), value: args[i + 1].clone() });
            i += 2;
        } else {
            out.push(Override { key: flag.to_string(), value: "true".to_string() });
            i += 1;
        }
        if out.last().is_some_and(|o| o.key.is_empty() || o.key.split('.').any(str::is_empty)) {
            return Err(Error::config("command line", arg.clone(), "malformed key"));
        }
    }
    Ok(out)
}

/// Parses an override value as YAML.
pub fn parse_value(text: &str) -> Result<Value> {
    if text.is_empty() {
        return Ok(Value::String(String::new()));
    }
    serde_saphyr::from_str::<Value>(text).or_else(|_| Ok(Value::String(text.to_string())))
}

/// Sets `key` (dotted) in `tree`, creating maps on the way; fails when a parent is not a map.
pub fn apply_override(tree: &mut Value, ov: &Override) -> Result<()> {
    let value = parse_value(&ov.value)?;
    let parts: Vec<&str> = ov.key.split('.').collect();
    let mut node = tree;
    for (depth, part) in parts.iter().enumerate() {
        if node.is_null() {
            *node = Value::Object(Map::new());
        }
        let Value::Object(map) = node else {
            return Err(Error::config("command line", ov.key.clone(), format!("`{}` is not a map", parts[..depth].join("."))));
        };
        if depth + 1 == parts.len() {
            map.insert(part.to_string(), value);
            return Ok(());
        }
        node = map.entry(part.to_string()).or_insert_with(|| Value::Object(Map::new()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn splits_pairs_equals_and_bare_flags() {
        let o = parse_override_args(&s(&["--a.b", "1", "--c=x", "--flag", "--d", "[1, 2]"])).unwrap();
        assert_eq!(o.len(), 4);
        assert_eq!(o[0], Override { key: "a.b".into(), value: "1".into() });
        assert_eq!(o[1].value, "x");
        assert_eq!(o[2], Override { key: "flag".into(), value: "true".into() });
        assert_eq!(parse_value(&o[3].value).unwrap(), serde_json::json!([1, 2]));
        assert!(parse_override_args(&s(&["oops"])).is_err());
        assert!(parse_override_args(&s(&["--a..b", "1"])).is_err());
    }

    #[test]
    fn applies_typed_values_and_refuses_scalar_parents() {
        let mut tree = serde_json::json!({"trainer": {"learning_rate": {"base": 1.0}}, "seed": 1});
        apply_override(&mut tree, &Override { key: "trainer.learning_rate.base".into(), value: "1e-4".into() }).unwrap();
        apply_override(&mut tree, &Override { key: "new.deep.key".into(), value: "true".into() }).unwrap();
        assert_eq!(tree["trainer"]["learning_rate"]["base"], serde_json::json!(1e-4));
        assert_eq!(tree["new"]["deep"]["key"], serde_json::json!(true));
        let err = apply_override(&mut tree, &Override { key: "seed.x".into(), value: "1".into() }).unwrap_err();
        assert!(err.to_string().contains("`seed` is not a map"), "{err}");
    }
}
