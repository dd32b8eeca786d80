//! Content digests, artefact keys and the explanation of why a key changed.
//!
//! An artefact's key is blake3 over a length-prefixed encoding of its [`KeyParts`]: stage name,
//! stage version, canonical parameters, the *content digests* of its inputs (never their keys, so
//! an upstream rebuild that yields identical bytes leaves this key unchanged: early cutoff) and an
//! optional backend fingerprint.
//!
//! Invariants:
//! - `key` knows nothing about files or the cache; it only hashes bytes and compares parts.
//! - Parameters are JSON values hashed by a structural walk: object keys sorted (serde_json's
//!   default `Map` is a `BTreeMap`), floats by bit pattern, NaN and infinities refused at the
//!   pipeline boundary. Two equal parameter sets therefore always hash alike.
//! - Explanations are derived from the very parts that were hashed (n2's "manifest implemented
//!   twice" idea), so `explain` can never disagree with what the key saw.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::fmt;
use std::sync::Arc;

/// A 32-byte blake3 digest of content (a blob, a manifest, a source file).
///
/// ```
/// use automoma::engine::key::Digest;
/// let d = Digest::of(b"door");
/// assert_eq!(Digest::from_hex(&d.to_hex()), Some(d));
/// assert_eq!(d.short().len(), 12);
/// ```
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Digest(pub(crate) [u8; 32]);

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

/// A stage instance's parameters: its own values plus an optional settings table shared by many
/// instances (one `Arc`, not one copy per artefact). It means, hashes and compares exactly as the
/// single JSON object `{ ...own, "settings": settings }`.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    own: Map<String, Value>,
    settings: Option<Arc<Value>>,
}

impl Params {
    /// `own` must be a JSON object without a `settings` key.
    pub fn new(own: Value, settings: Option<Arc<Value>>) -> Params {
        let Value::Object(own) = own else { panic!("parameters are a JSON object") };
        assert!(!own.contains_key("settings") || settings.is_none(), "`settings` is given twice");
        Params { own, settings }
    }

    /// The parameters as one JSON object.
    pub(crate) fn to_value(&self) -> Value {
        let mut m = self.own.clone();
        if let Some(s) = &self.settings {
            m.insert("settings".into(), (**s).clone());
        }
        Value::Object(m)
    }

    fn hash_into(&self, buf: &mut Vec<u8>) {
        let Some(settings) = &self.settings else { return encode_map(buf, &self.own) };
        // The same bytes as `encode_value` of the merged object: keys in order, `settings` in its
        // sorted place.
        buf.push(b'o');
        buf.extend_from_slice(&(self.own.len() as u64 + 1).to_le_bytes());
        let mut placed = false;
        for (k, v) in &self.own {
            if !placed && k.as_str() > "settings" {
                put_buf(buf, b"settings");
                encode_value(buf, settings);
                placed = true;
            }
            put_buf(buf, k.as_bytes());
            encode_value(buf, v);
        }
        if !placed {
            put_buf(buf, b"settings");
            encode_value(buf, settings);
        }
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
    /// The artefact key: see [`key_of`].
    ///
    /// ```
    /// use automoma::engine::key::{Digest, KeyInput, KeyParts};
    /// let parts = |scale: f64| KeyParts {
    ///     stage: "scale_object".into(),
    ///     version: 1,
    ///     params: serde_json::json!({ "scale": scale }),
    ///     inputs: vec![KeyInput { label: "assets/door.urdf".into(), digest: Digest::of(b"<robot/>") }],
    ///     backend: None,
    /// };
    /// assert_ne!(parts(1.0).key(), parts(0.8).key());
    /// assert_eq!(parts(0.8).diff(&parts(1.0)), ["params.scale changed 1.0 -> 0.8"]);
    /// ```
    pub fn key(&self) -> Digest {
        let mut buf = Vec::with_capacity(256);
        encode_value(&mut buf, &self.params);
        key_from_encoded(
            &self.stage,
            self.version,
            &buf,
            self.inputs.iter().map(|i| (i.label.as_str(), &i.digest)),
            self.backend.as_deref(),
        )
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

/// The artefact key from borrowed parts: blake3 over a length-prefixed encoding of the stage
/// name, version, parameters (a structural encoding: type tags, sorted keys, floats by bit
/// pattern), each input's label and digest, and the backend fingerprint.
pub(crate) fn key_of<'a>(
    stage: &str,
    version: u32,
    params: &Params,
    inputs: impl ExactSizeIterator<Item = (&'a str, &'a Digest)>,
    backend: Option<&str>,
) -> Digest {
    thread_local! {
        static BUF: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    BUF.with_borrow_mut(|buf| {
        buf.clear();
        params.hash_into(buf);
        key_from_encoded(stage, version, buf, inputs, backend)
    })
}

fn key_from_encoded<'a>(
    stage: &str,
    version: u32,
    encoded_params: &[u8],
    inputs: impl ExactSizeIterator<Item = (&'a str, &'a Digest)>,
    backend: Option<&str>,
) -> Digest {
    let mut h = blake3::Hasher::new();
    put(&mut h, KEY_DOMAIN);
    put(&mut h, stage.as_bytes());
    h.update(&version.to_le_bytes());
    put(&mut h, encoded_params);
    h.update(&(inputs.len() as u64).to_le_bytes());
    for (label, digest) in inputs {
        put(&mut h, label.as_bytes());
        h.update(&digest.0);
    }
    match backend {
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

/// Writes a JSON value unambiguously: a type tag, then a length-prefixed body. Object keys come
/// sorted (serde_json's `Map` is a `BTreeMap`); numbers by their exact representation (integers
/// as integers, floats by bit pattern), so 1 and 1.0 differ as they do in JSON.
fn encode_value(buf: &mut Vec<u8>, v: &Value) {
    match v {
        Value::Null => buf.push(b'n'),
        Value::Bool(b) => buf.push(if *b { b't' } else { b'f' }),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                buf.push(b'i');
                buf.extend_from_slice(&i.to_le_bytes());
            } else if let Some(u) = n.as_u64() {
                buf.push(b'u');
                buf.extend_from_slice(&u.to_le_bytes());
            } else {
                buf.push(b'd');
                buf.extend_from_slice(&n.as_f64().unwrap_or(f64::NAN).to_bits().to_le_bytes());
            }
        }
        Value::String(s) => {
            buf.push(b's');
            put_buf(buf, s.as_bytes());
        }
        Value::Array(a) => {
            buf.push(b'a');
            buf.extend_from_slice(&(a.len() as u64).to_le_bytes());
            for x in a {
                encode_value(buf, x);
            }
        }
        Value::Object(m) => encode_map(buf, m),
    }
}

fn encode_map(buf: &mut Vec<u8>, m: &Map<String, Value>) {
    buf.push(b'o');
    buf.extend_from_slice(&(m.len() as u64).to_le_bytes());
    for (k, x) in m {
        put_buf(buf, k.as_bytes());
        encode_value(buf, x);
    }
}

fn put_buf(buf: &mut Vec<u8>, bytes: &[u8]) {
    buf.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
    buf.extend_from_slice(bytes);
}

fn put(h: &mut blake3::Hasher, bytes: &[u8]) {
    h.update(&(bytes.len() as u64).to_le_bytes());
    h.update(bytes);
}

/// Canonical JSON text of a value: sorted keys (serde_json's `Map` is ordered), no whitespace.
pub(crate) fn canonical_json(v: &serde_json::Value) -> String {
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
    fn parameter_structure_is_unambiguous() {
        let k = |p: serde_json::Value| key_of("s", 1, &Params::new(p, None), std::iter::empty(), None);
        assert_ne!(k(json!({"a": "bc"})), k(json!({"ab": "c"})));
        assert_ne!(k(json!({"x": [["a"], "b"]})), k(json!({"x": [["a", "b"]]})));
        assert_ne!(k(json!({"x": 1})), k(json!({"x": 1.0})));
        assert_ne!(k(json!({"x": 0.1})), k(json!({"x": 0.1000001})));
        assert_eq!(k(json!({"x": 0.1, "y": [1, 2]})), k(json!({"y": [1, 2], "x": 0.1})));
    }

    #[test]
    fn shared_settings_hash_as_if_merged() {
        let settings = Arc::new(json!({"steps": 32, "dt_s": 0.05}));
        for own in [json!({}), json!({"a": 1}), json!({"seed": 9, "a": 1}), json!({"zz": 1, "a": [1, 2]})] {
            let p = Params::new(own.clone(), Some(settings.clone()));
            let merged = p.to_value();
            assert_eq!(merged["settings"]["steps"], 32);
            let parts = KeyParts { stage: "s".into(), version: 1, params: merged, inputs: vec![], backend: None };
            assert_eq!(key_of("s", 1, &p, std::iter::empty(), None), parts.key(), "{own}");
        }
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
