//! Shards: a stable 1/N of a pipeline's task matrix and what it needs upstream.
//!
//! The unit of work is a dataset entry: a task that is not a sequence's step, or a sequence (its
//! steps come with it). Unit `id` belongs to shard `blake3("automoma-shard" ‖ id) mod N`, so a
//! unit's shard depends on its own id and `N` only: adding, removing or reordering other tasks
//! moves no unit, and ids are names (never positions). A shard's graph is its units'
//! `trajectories` and `render` artefacts with everything they depend on
//! (`Graph::upstream_of`); the dataset is no shard's: a run of the whole pipeline after the
//! shards finds every unit cached and builds only the dataset. Shards that need the same
//! upstream artefact (a robot's spheres, a kitchen, a field) share it through the cache's
//! per-key lock: one builds it, the others wait and find it cached.

use crate::engine::graph::Graph;
use crate::pipeline::Spec;
use crate::stages;
use std::fmt;

/// Shard `index` of `count` (1-based, as `--shard 2/4` is written).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

/// The most shards a pipeline can be split into.
pub const MAX_SHARDS: u32 = 100_000;

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Shard, String> {
        let expected = || format!("`{s}`: expected I/N with 1 <= I <= N <= {MAX_SHARDS}, e.g. 2/4");
        let (i, n) = s.split_once('/').ok_or_else(expected)?;
        let (index, count): (u32, u32) =
            (i.trim().parse().map_err(|_| expected())?, n.trim().parse().map_err(|_| expected())?);
        if index == 0 || index > count || count > MAX_SHARDS {
            return Err(expected());
        }
        Ok(Shard { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The 1-based shard of `count` that unit `id` belongs to.
pub fn shard_of(id: &str, count: u32) -> u32 {
    let mut h = blake3::Hasher::new();
    h.update(b"automoma-shard");
    h.update(id.as_bytes());
    let x = u64::from_le_bytes(h.finalize().as_bytes()[..8].try_into().expect("8 bytes"));
    (x % u64::from(count.max(1))) as u32 + 1
}

/// The ids of the pipeline's units (tasks that are no sequence's step, then sequences), in the
/// pipeline's order.
pub fn units(spec: &Spec) -> Vec<&str> {
    let tasks = spec.tasks.iter().filter(|t| t.part_of.is_none()).map(|t| t.id.as_str());
    tasks.chain(spec.sequences.iter().map(|s| s.id.as_str())).collect()
}

/// What shard `shard` of `graph` (the expansion of `spec`) builds: the shard's units with
/// everything upstream of them, nothing else.
pub fn shard(spec: &Spec, graph: &Graph, shard: Shard) -> Graph {
    let roots: Vec<_> = units(spec)
        .into_iter()
        .filter(|id| shard_of(id, shard.count) == shard.index)
        .flat_map(|id| {
            [stages::trajectories::KIND, stages::render::KIND].map(|k| graph.find(&format!("{}/{id}", k.name())))
        })
        .flatten()
        .collect();
    graph.upstream_of(&roots)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_refuse_what_is_out_of_range() {
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        assert_eq!(" 1 / 1 ".parse::<Shard>(), Ok(Shard { index: 1, count: 1 }));
        for bad in ["0/4", "5/4", "1/0", "4", "a/b", "-1/3", "1/100001"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        assert_eq!(Shard { index: 3, count: 7 }.to_string(), "3/7");
    }

    #[test]
    fn a_units_shard_depends_on_its_id_and_the_count_only() {
        let ids: Vec<String> = (0..2000).map(|k| format!("open-door/summit_franka/sektion/kitchen-{k}/0.8")).collect();
        let counts = |n: u32| {
            let mut c = vec![0usize; n as usize];
            for id in &ids {
                c[shard_of(id, n) as usize - 1] += 1;
            }
            c
        };
        // Balanced to within a few percent of 500 per shard at this size.
        for c in counts(4) {
            assert!((440..=560).contains(&c), "{c}");
        }
        assert_eq!(counts(1), [2000]);
        // Stable: a unit's shard is a function of (id, count); two calls agree (no hidden state).
        assert!(ids.iter().all(|id| shard_of(id, 7) == shard_of(id, 7)));
        // Fixed values, so a change of the rule shows here (and in the README's promise).
        let fixed: Vec<u32> = ["a", "b", "c", "d"].iter().map(|id| shard_of(id, 4)).collect();
        assert_eq!(fixed, FIXED_SHARDS);
    }

    /// `shard_of` of "a", "b", "c", "d" with 4 shards, as first computed.
    const FIXED_SHARDS: [u32; 4] = [2, 4, 3, 2];
}
