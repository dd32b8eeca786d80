//! The dataset written a window of tasks at a time ([`Writer`]): the Parquet tables
//! (`crate::outputs::tables`), the LeRobot and MCAP exports asked for, and the card
//! (`crate::outputs::dataset`).

use crate::outputs::dataset::{Card, CardTally};
use crate::outputs::episodes::{Collected, TaskParam};
use crate::outputs::parquet::{DatasetError, FileEntry};
use std::collections::BTreeMap;
use std::path::Path;

/// What the formats to write are, and how.
#[derive(Clone, Debug)]
pub struct WriteOptions {
    /// Steps and renders parts are closed once past this size, bytes.
    pub target_bytes: u64,
    /// zstd level of every Parquet file.
    pub level: i32,
    pub lerobot: bool,
    /// LeRobot v2.1 (`lerobot_v21/`) with GR00T's `modality.json`.
    pub lerobot_v21: bool,
    pub mcap: bool,
    /// robomimic HDF5 (`hdf5/`).
    pub hdf5: bool,
    /// DP3's zarr point clouds (`zarr/`).
    pub zarr: bool,
}

/// The dataset being written into a folder, a window of tasks at a time ([`Writer::add`]):
/// the Parquet tables, the LeRobot and MCAP exports asked for, and what the card will say.
/// Files hold the same bytes however the tasks were windowed.
pub struct Writer<'a> {
    root: &'a Path,
    tables: crate::outputs::tables::Tables<'a>,
    lerobot: Option<crate::outputs::lerobot::Writer>,
    lerobot_v21: Option<crate::outputs::lerobot::Writer>,
    mcap: Option<crate::outputs::mcap_log::Writer>,
    hdf5: Option<crate::outputs::hdf5::Writer>,
    zarr: Option<crate::outputs::zarr::Writer>,
    card: CardTally,
}

impl<'a> Writer<'a> {
    /// A dataset of `head`'s groups (planned and named) for the tasks `params` (every task, in
    /// order), with `cameras` per group: the cameras that rendered every frame of its episodes
    /// (`crate::outputs::lerobot::per_frame_cameras`), LeRobot's image features.
    pub fn new(
        root: &'a Path,
        head: &Collected,
        params: &[TaskParam<'_>],
        cameras: Vec<crate::outputs::lerobot::Images>,
        opts: &WriteOptions,
    ) -> Writer<'a> {
        use crate::outputs::{lerobot, mcap_log};
        Writer {
            root,
            tables: crate::outputs::tables::Tables::new(root, head, opts.target_bytes, opts.level),
            lerobot: opts.lerobot.then(|| {
                lerobot::Writer::new(&root.join("lerobot"), head, cameras.clone(), opts.level, lerobot::Layout::V30)
            }),
            lerobot_v21: opts.lerobot_v21.then(|| {
                lerobot::Writer::new(&root.join("lerobot_v21"), head, cameras, opts.level, lerobot::Layout::V21)
            }),
            mcap: opts.mcap.then(|| mcap_log::Writer::new(&root.join("mcap"), params)),
            hdf5: opts.hdf5.then(|| crate::outputs::hdf5::Writer::new(&root.join("hdf5"), head)),
            zarr: opts.zarr.then(|| crate::outputs::zarr::Writer::new(&root.join("zarr"))),
            card: CardTally::default(),
        }
    }

    /// Writes a window's tasks and episodes.
    pub fn add(&mut self, c: &Collected) -> Result<(), DatasetError> {
        self.tables.add(c)?;
        for w in [&mut self.lerobot, &mut self.lerobot_v21].into_iter().flatten() {
            w.add(c)?;
        }
        if let Some(w) = &mut self.mcap {
            w.add(c)?;
        }
        if let Some(w) = &mut self.hdf5 {
            w.add(c)?;
        }
        if let Some(w) = &mut self.zarr {
            w.add(c)?;
        }
        self.card.add(c);
        Ok(())
    }

    /// Closes every file and writes the card, `dataset.json`, with `validity` (every task's
    /// [`crate::outputs::dataset::validity_of`] summed) and `more` files the caller wrote (by kind).
    pub fn finish(
        self,
        head: &Collected,
        validity: serde_json::Value,
        more: BTreeMap<String, Vec<FileEntry>>,
    ) -> Result<Card, DatasetError> {
        let mut files = self.tables.finish(&head.groups)?;
        if let Some(w) = self.lerobot {
            files.insert("lerobot".into(), w.finish(head)?);
        }
        if let Some(w) = self.lerobot_v21 {
            files.insert("lerobot_v21".into(), w.finish(head)?);
        }
        if let Some(w) = self.mcap {
            files.insert("mcap".into(), w.finish()?);
        }
        if let Some(w) = self.hdf5 {
            files.insert("hdf5".into(), w.finish(head)?);
        }
        if let Some(w) = self.zarr {
            files.insert("zarr".into(), w.finish(head)?);
        }
        files.extend(more);
        self.card.write(head, self.root, files, validity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::outputs::synthetic;

    /// Every file under `dir`, by relative path, with its bytes.
    fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
        let paths = crate::outputs::release::list_files(dir).unwrap();
        paths.into_iter().map(|rel| (rel.clone(), std::fs::read(dir.join(rel)).unwrap())).collect()
    }

    #[test]
    fn the_bytes_do_not_depend_on_the_windows() {
        // Six tasks of two robots, 40 episodes each: written a task at a time (as the stage
        // does) and all at once, across many batches of every table (test batch sizes).
        let (robots, tasks, per, steps) = (2, 6, 40, 10);
        let head = synthetic::head(robots);
        let params: Vec<_> = (0..tasks).map(|t| synthetic::param(t, robots)).collect();
        let windows = || (0..tasks).map(|t| synthetic::window(&head, t, per, steps, t * per)).collect::<Vec<_>>();
        let opts = WriteOptions {
            target_bytes: 64 * 1024,
            level: 1,
            lerobot: true,
            lerobot_v21: true,
            mcap: false,
            hdf5: true,
            zarr: false,
        };
        let tmp = tempfile::tempdir().unwrap();
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        let mut w = Writer::new(&a, &head, &params, vec![Default::default(); robots], &opts);
        for c in windows() {
            w.add(&c).unwrap();
        }
        let card = w.finish(&head, serde_json::json!({}), BTreeMap::new()).unwrap();
        assert_eq!((card.episodes, card.steps), ((tasks * per) as u64, (tasks * per * steps) as u64));
        let mut w = Writer::new(&b, &head, &params, vec![Default::default(); robots], &opts);
        w.add(&synthetic::merge(windows())).unwrap();
        w.finish(&head, serde_json::json!({}), BTreeMap::new()).unwrap();
        let (fa, fb) = (files(&a), files(&b));
        assert!(fa.len() > 10 && fa.keys().any(|k| k.contains("part-00001")), "{:?}", fa.keys());
        assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
        for (k, v) in &fa {
            assert!(*v == fb[k], "{k} differs");
        }
        // 240 episodes: four batches of episodes.parquet, fifteen of each group's meta/episodes.
        let eps = crate::outputs::parquet::read_parquet(&a.join("episodes.parquet")).unwrap();
        assert_eq!(eps.iter().map(|b| b.num_rows()).sum::<usize>(), tasks * per);
    }
}
