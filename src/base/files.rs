//! Named files a library produces in memory: relative, `/`-separated names and their bytes. A
//! generator returns its files; the stage that ran it writes them into its output folder. Names
//! are kept in order, so what a library produces can be compared and hashed as it is.

use std::collections::BTreeMap;

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Files(BTreeMap<String, Vec<u8>>);

impl Files {
    pub(crate) fn new() -> Files {
        Files::default()
    }

    /// Adds file `name` (replacing one of that name).
    pub(crate) fn put(&mut self, name: impl Into<String>, bytes: impl Into<Vec<u8>>) {
        self.0.insert(name.into(), bytes.into());
    }

    /// The files in name order.
    pub(crate) fn iter(&self) -> impl Iterator<Item = (&str, &[u8])> {
        self.0.iter().map(|(n, b)| (n.as_str(), b.as_slice()))
    }

    /// Writes every file under `dir` (parent folders created), for tests and tools that want the
    /// files on disk.
    pub fn write_to(&self, dir: &std::path::Path) -> std::io::Result<()> {
        for (name, bytes) in self.iter() {
            let p = dir.join(name);
            if let Some(parent) = p.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(&p, bytes)?;
        }
        Ok(())
    }
}
