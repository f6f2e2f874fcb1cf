//! Deserialisers for values that StarVLA configs write loosely: PyYAML reads `1e-05` (no dot) as a
//! string, OmegaConf CLI overrides turn an empty `--trainer.freeze_modules` into `true`, and some
//! files write booleans as the strings "False"/"True".

use serde::{Deserialize, Deserializer, de::Error as _};

#[derive(Deserialize)]
#[serde(untagged)]
enum NumOrStr {
    Num(f64),
    Str(String),
}

/// An f64 given as a number or a float-like string.
pub fn f64_lenient<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    match NumOrStr::deserialize(d)? {
        NumOrStr::Num(v) => Ok(v),
        NumOrStr::Str(s) => s.trim().parse().map_err(|_| D::Error::custom(format!("expected a number, got the string {s:?}"))),
    }
}

/// An optional f64 given as a number, a float-like string or null.
pub fn opt_f64_lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    #[derive(Deserialize)]
    struct W(#[serde(deserialize_with = "f64_lenient")] f64);
    Ok(Option::<W>::deserialize(d)?.map(|w| w.0))
}

/// A map of name -> f64 with lenient values (StarVLA's `learning_rate` groups).
pub fn lr_map_lenient<'de, D: Deserializer<'de>>(d: D) -> Result<indexmap::IndexMap<String, f64>, D::Error> {
    #[derive(Deserialize)]
    struct W(#[serde(deserialize_with = "f64_lenient")] f64);
    let m = indexmap::IndexMap::<String, W>::deserialize(d)?;
    Ok(m.into_iter().map(|(k, v)| (k, v.0)).collect())
}

#[derive(Deserialize)]
#[serde(untagged)]
enum BoolOrStr {
    Bool(bool),
    Str(String),
}

/// A bool given as a bool or as "true"/"false" in any case.
pub fn bool_lenient<'de, D: Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
    match BoolOrStr::deserialize(d)? {
        BoolOrStr::Bool(b) => Ok(b),
        BoolOrStr::Str(s) => match s.trim().to_ascii_lowercase().as_str() {
            "true" | "yes" | "1" => Ok(true),
            "false" | "no" | "0" | "" => Ok(false),
            _ => Err(D::Error::custom(format!("expected true or false, got {s:?}"))),
        },
    }
}

/// A comma-separated list of module paths; `true`/`false`/null (what an empty CLI value becomes)
/// mean none.
pub fn module_list<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum L {
        Str(String),
        List(Vec<String>),
        Bool(#[allow(dead_code)] bool),
    }
    Ok(match Option::<L>::deserialize(d)? {
        Some(L::Str(s)) => split_modules(&s),
        Some(L::List(v)) => v.iter().flat_map(|s| split_modules(s)).collect(),
        Some(L::Bool(_)) | None => Vec::new(),
    })
}

/// `"a, b.c,"` -> `["a", "b.c"]`.
pub fn split_modules(s: &str) -> Vec<String> {
    s.split(',').map(str::trim).filter(|p| !p.is_empty()).map(str::to_string).collect()
}

/// Writes a module list back as StarVLA's comma-separated string.
pub fn ser_module_list<S: serde::Serializer>(v: &[String], s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&v.join(","))
}
