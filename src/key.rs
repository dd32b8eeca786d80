//! Content digests, artefact keys and the explanation of why a key changed.
//!
//! An artefact's key is blake3 over a length-prefixed encoding of its [`KeyParts`]: stage name,
//! stage version, canonical parameters, the *content digests* of its inputs (never their keys, so
//! an upstream rebuild that yields identical bytes leaves this key unchanged: early cutoff) and an
//! optional backend fingerprint.
//!
//! Invariants:
//! - `key` knows nothing about files or the cache; it only hashes bytes and compares parts.
//! - Parameters are canonical JSON: object keys sorted (serde_json's default `Map` is a
//!   `BTreeMap`), floats written in shortest round-trip form, NaN and infinities refused at the
//!   pipeline boundary. Two equal parameter sets therefore always encode to equal bytes.
//! - Explanations are derived from the very parts that were hashed (n2's "manifest implemented
//!   twice" idea), so `explain` can never disagree with what the key saw.

use serde::{Deserialize, Serialize};
use std::fmt;

/// A 32-byte blake3 digest of content (a blob, a manifest, a source file).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Digest(pub [u8; 32]);

impl Digest {
    /// Digest of a byte slice.
    pub fn of(bytes: &[u8]) -> Digest {
        Digest(*blake3::hash(bytes).as_bytes())
    }

    /// Lower-case hexadecimal form (64 characters).
    pub fn to_hex(&self) -> String {
        blake3::Hash::from_bytes(self.0).to_hex().to_string()
    }

    /// Parses the 64-character hexadecimal form.
    pub fn from_hex(s: &str) -> Option<Digest> {
        blake3::Hash::from_hex(s).ok().map(|h| Digest(*h.as_bytes()))
    }

    /// The first 12 hex characters, for people.
    pub fn short(&self) -> String {
        self.to_hex()[..12].to_string()
    }
}

impl From<blake3::Hash> for Digest {
    fn from(h: blake3::Hash) -> Digest {
        Digest(*h.as_bytes())
    }
}

impl fmt::Debug for Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Digest({})", self.short())
    }
}

impl fmt::Display for Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_hex())
    }
}

impl Serialize for Digest {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_hex())
    }
}

impl<'de> Deserialize<'de> for Digest {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Digest, D::Error> {
        let s = String::deserialize(d)?;
        Digest::from_hex(&s).ok_or_else(|| serde::de::Error::custom("expected a 64-digit hex digest"))
    }
}

/// One input of an artefact as it enters the key: a label people understand (the source path
/// relative to the project, or the upstream artefact id) and the content digest.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyInput {
    pub label: String,
    pub digest: Digest,
}

/// Everything an artefact key is computed from, kept beside the key so a rebuild can be explained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyParts {
    pub stage: String,
    pub version: u32,
    pub params: serde_json::Value,
    pub inputs: Vec<KeyInput>,
    /// Present only for stages whose bytes depend on the compute backend.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backend: Option<String>,
}

const KEY_DOMAIN: &[u8] = b"automoma-artefact-key-v1";

impl KeyParts {
    /// The artefact key: blake3 over a length-prefixed encoding of every part.
    pub fn key(&self) -> Digest {
        let mut h = blake3::Hasher::new();
        put(&mut h, KEY_DOMAIN);
        put(&mut h, self.stage.as_bytes());
        h.update(&self.version.to_le_bytes());
        put(&mut h, canonical_json(&self.params).as_bytes());
        h.update(&(self.inputs.len() as u64).to_le_bytes());
        for input in &self.inputs {
            put(&mut h, input.label.as_bytes());
            h.update(&input.digest.0);
        }
        match &self.backend {
            None => {
                h.update(&[0]);
            }
            Some(b) => {
                h.update(&[1]);
                put(&mut h, b.as_bytes());
            }
        }
        h.finalize().into()
    }

    /// Why `self` (now) differs from `before` (the last build of the same artefact id), as plain
    /// sentences, most fundamental first. Empty when the parts are equal.
    pub fn diff(&self, before: &KeyParts) -> Vec<String> {
        let mut out = Vec::new();
        if self.stage != before.stage {
            out.push(format!("stage changed {} -> {}", before.stage, self.stage));
        }
        if self.version != before.version {
            out.push(format!("stage version {} -> {}", before.version, self.version));
        }
        diff_json("params", &before.params, &self.params, &mut out);
        for input in &self.inputs {
            match before.inputs.iter().find(|i| i.label == input.label) {
                Some(old) if old.digest == input.digest => {}
                Some(_) => out.push(format!("input {} changed", input.label)),
                None => out.push(format!("input {} added", input.label)),
            }
        }
        for old in &before.inputs {
            if !self.inputs.iter().any(|i| i.label == old.label) {
                out.push(format!("input {} removed", old.label));
            }
        }
        if self.backend != before.backend {
            out.push(format!(
                "backend changed {} -> {}",
                before.backend.as_deref().unwrap_or("none"),
                self.backend.as_deref().unwrap_or("none")
            ));
        }
        out
    }
}

fn put(h: &mut blake3::Hasher, bytes: &[u8]) {
    h.update(&(bytes.len() as u64).to_le_bytes());
    h.update(bytes);
}

/// Canonical JSON text of a value: sorted keys (serde_json's `Map` is ordered), no whitespace.
pub fn canonical_json(v: &serde_json::Value) -> String {
    serde_json::to_string(v).expect("a serde_json::Value always serialises")
}

fn show(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        other => canonical_json(other),
    }
}

fn diff_json(path: &str, before: &serde_json::Value, now: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    match (before, now) {
        (Value::Object(a), Value::Object(b)) => {
            for (k, vb) in b {
                let p = format!("{path}.{k}");
                match a.get(k) {
                    Some(va) => diff_json(&p, va, vb, out),
                    None => out.push(format!("{p} added = {}", show(vb))),
                }
            }
            for k in a.keys() {
                if !b.contains_key(k) {
                    out.push(format!("{path}.{k} removed"));
                }
            }
        }
        (a, b) if a == b => {}
        (Value::Number(a), Value::Number(b)) => {
            // Show floats the way people wrote them: 1 and 1.0 are the same number to a user.
            let fa = a.as_f64().map(fmt_num).unwrap_or_else(|| a.to_string());
            let fb = b.as_f64().map(fmt_num).unwrap_or_else(|| b.to_string());
            out.push(format!("{path} changed {fa} -> {fb}"));
        }
        (a, b) => out.push(format!("{path} changed {} -> {}", show(a), show(b))),
    }
}

fn fmt_num(x: f64) -> String {
    if x.fract() == 0.0 && x.abs() < 1e15 { format!("{x:.1}") } else { format!("{x}") }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn parts(scale: f64, input: &[u8]) -> KeyParts {
        KeyParts {
            stage: "scale_object".into(),
            version: 1,
            params: json!({"scale": scale, "name": "door"}),
            inputs: vec![KeyInput { label: "objects/door.urdf".into(), digest: Digest::of(input) }],
            backend: None,
        }
    }

    #[test]
    fn key_depends_on_every_part() {
        let base = parts(1.0, b"a");
        let k = base.key();
        assert_eq!(k, parts(1.0, b"a").key());
        assert_ne!(k, parts(0.8, b"a").key());
        assert_ne!(k, parts(1.0, b"b").key());
        let mut v = base.clone();
        v.version = 2;
        assert_ne!(k, v.key());
        let mut b = base.clone();
        b.backend = Some("cpu".into());
        assert_ne!(k, b.key());
        let mut s = base.clone();
        s.stage = "akr".into();
        assert_ne!(k, s.key());
    }

    #[test]
    fn length_prefixes_prevent_ambiguous_concatenation() {
        let mut a = parts(1.0, b"x");
        let mut b = parts(1.0, b"x");
        a.inputs[0].label = "ab".into();
        b.inputs[0].label = "a".into();
        b.stage = "scale_objectb".into();
        assert_ne!(a.key(), b.key());
    }

    #[test]
    fn diff_names_the_parameter_and_values() {
        let now = parts(0.8, b"a");
        let before = parts(1.0, b"a");
        assert_eq!(now.diff(&before), vec!["params.scale changed 1.0 -> 0.8".to_string()]);
        let changed_input = parts(1.0, b"b");
        assert_eq!(changed_input.diff(&before), vec!["input objects/door.urdf changed".to_string()]);
        let mut v = before.clone();
        v.version = 3;
        assert_eq!(v.diff(&before), vec!["stage version 1 -> 3".to_string()]);
        assert!(before.diff(&before).is_empty());
    }

    #[test]
    fn digest_hex_round_trip() {
        let d = Digest::of(b"hello");
        assert_eq!(Digest::from_hex(&d.to_hex()), Some(d));
        assert_eq!(d.short().len(), 12);
        assert!(Digest::from_hex("zz").is_none());
    }
}
