//! Name -> constructor tables. `framework.name` and `framework.action_model.action_model_type` in
//! YAML pick entries here; no other code matches on those names.

use crate::error::{Error, Result};

/// A table of named entries (constructors, usually) with aliases.
pub struct Registry<T> {
    kind: &'static str,
    entries: Vec<(String, T)>,
    aliases: Vec<(String, String)>,
}

impl<T> Registry<T> {
    /// An empty registry of `kind` (used in error messages: "unknown framework `X`").
    pub fn new(kind: &'static str) -> Self {
        Self { kind, entries: Vec::new(), aliases: Vec::new() }
    }

    /// Adds an entry; a second entry of the same name replaces the first.
    pub fn register(mut self, name: impl Into<String>, entry: T) -> Self {
        let name = name.into();
        self.entries.retain(|(n, _)| *n != name);
        self.entries.push((name, entry));
        self
    }

    /// Makes `alias` resolve to `target`.
    pub fn alias(mut self, alias: impl Into<String>, target: impl Into<String>) -> Self {
        self.aliases.push((alias.into(), target.into()));
        self
    }

    /// The entry called `name` (or an alias of it).
    pub fn get(&self, name: &str) -> Result<&T> {
        let resolved = self.aliases.iter().find(|(a, _)| a == name).map_or(name, |(_, t)| t.as_str());
        self.entries.iter().find(|(n, _)| n == resolved).map(|(_, e)| e).ok_or_else(|| Error::Unknown {
            kind: self.kind,
            name: name.to_string(),
            known: self.names().join(", "),
        })
    }

    /// Registered names and aliases, sorted.
    pub fn names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.entries.iter().map(|(n, _)| n.clone()).chain(self.aliases.iter().map(|(a, _)| a.clone())).collect();
        names.sort();
        names
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolves_names_and_aliases_and_lists_known_on_error() {
        let r = Registry::new("framework").register("QwenPI", 1).register("QwenOFT", 2).alias("QwenFM", "QwenPI");
        assert_eq!(*r.get("QwenPI").unwrap(), 1);
        assert_eq!(*r.get("QwenFM").unwrap(), 1);
        let err = r.get("QwenXYZ").unwrap_err().to_string();
        assert!(err.contains("unknown framework `QwenXYZ`"), "{err}");
        assert!(err.contains("QwenFM, QwenOFT, QwenPI"), "{err}");
    }
}
