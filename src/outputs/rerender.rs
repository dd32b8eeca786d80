//! `automoma render`: a finished dataset re-rendered from other cameras, by replaying its
//! episodes' states through the dataset's own AKR URDFs and scene files.

use crate::outputs::dataset::{read_card, render_columns};
use crate::outputs::parquet::{DatasetError, FileEntry, ParquetFile, batch, columns_json, read_parquet};
use crate::outputs::render::rig::{Replay, Shots, render_trajectories};
use crate::planning::gpu::Gpu;
use arrow_array::{ArrayRef, FixedSizeListArray, Float64Array};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Re-renders a finished dataset by replaying its trajectories: the states of `steps/` through
/// the dataset's own AKR URDFs and scene files, with the cameras of `settings`. Writes
/// `out/<group>/part-00000.parquet` (the columns of `renders/`) and `out/info/<k>.json` (one
/// per AKR and scene, named in the rows' `render_info`-like order). Returns the files written.
pub(crate) fn rerender(
    dir: &Path,
    shots: &Shots<'_>,
    seed: u64,
    out: &Path,
    gpu: &Gpu,
) -> Result<Vec<FileEntry>, DatasetError> {
    use arrow_array::{Array, Float32Array, Int64Array, ListArray, StringArray};
    let card = read_card(dir)?;
    let bad = |m: String| DatasetError::Input { what: dir.display().to_string(), message: m };
    let mut eps: Vec<(i64, String, String, String, usize, f64, String)> = Vec::new(); // index, group, akr, scene, grasp, dt, object
    for b in read_parquet(&dir.join("episodes.parquet"))? {
        let s = |n: &str| {
            b.column_by_name(n)
                .and_then(|c| c.as_any().downcast_ref::<StringArray>().cloned())
                .ok_or_else(|| bad(format!("episodes.parquet has no string column `{n}`")))
        };
        let (group, akr, scene, object, kind) =
            (s("group")?, s("akr_urdf")?, s("scene_file")?, s("object")?, s("task_kind")?);
        let idx = b
            .column_by_name("episode_index")
            .and_then(|c| c.as_any().downcast_ref::<Int64Array>().cloned())
            .ok_or_else(|| bad("no episode_index".into()))?;
        let dt = b
            .column_by_name("dt_s")
            .and_then(|c| c.as_any().downcast_ref::<Float64Array>().cloned())
            .ok_or_else(|| bad("no dt_s".into()))?;
        let grasps = b
            .column_by_name("grasp_ids")
            .and_then(|c| c.as_any().downcast_ref::<ListArray>().cloned())
            .ok_or_else(|| bad("no grasp_ids".into()))?;
        for r in 0..b.num_rows() {
            // A sequence's states are no one AKR's: not replayed yet.
            if kind.value(r) == "sequence" {
                continue;
            }
            let g = grasps.value(r);
            let g0 = g
                .as_any()
                .downcast_ref::<arrow_array::Int32Array>()
                .and_then(|a| a.iter().next().flatten())
                .unwrap_or(0) as usize;
            eps.push((
                idx.value(r),
                group.value(r).to_string(),
                akr.value(r).to_string(),
                scene.value(r).to_string(),
                g0,
                dt.value(r),
                object.value(r).to_string(),
            ));
        }
    }
    let mut states: BTreeMap<i64, Vec<Vec<f64>>> = BTreeMap::new();
    let mut held: BTreeMap<i64, Vec<Option<usize>>> = BTreeMap::new();
    for f in card.files.get("steps").into_iter().flatten() {
        for b in read_parquet(&dir.join(&f.path))? {
            let idx = b
                .column_by_name("episode_index")
                .and_then(|c| c.as_any().downcast_ref::<Int64Array>().cloned())
                .ok_or_else(|| bad(format!("{}: no episode_index", f.path)))?;
            let st = b
                .column_by_name("state")
                .and_then(|c| c.as_any().downcast_ref::<FixedSizeListArray>().cloned())
                .ok_or_else(|| bad(format!("{}: no state", f.path)))?;
            let gr = b
                .column_by_name("grasp")
                .and_then(|c| c.as_any().downcast_ref::<arrow_array::Int32Array>().cloned())
                .ok_or_else(|| bad(format!("{}: no grasp", f.path)))?;
            for r in 0..b.num_rows() {
                let v = st.value(r);
                let v = v.as_any().downcast_ref::<Float32Array>().ok_or_else(|| bad("state is not float32".into()))?;
                states.entry(idx.value(r)).or_default().push(v.values().iter().map(|x| *x as f64).collect());
                held.entry(idx.value(r)).or_default().push(usize::try_from(gr.value(r)).ok());
            }
        }
    }
    let io = |path: &Path, e| DatasetError::Io { path: path.into(), source: e };
    if out.exists() && std::fs::read_dir(out).map_err(|e| io(out, e))?.next().is_some() {
        return Err(DatasetError::Input {
            what: out.display().to_string(),
            message: "already exists and is not empty".into(),
        });
    }
    let mut files = Vec::new();
    let cols = render_columns();
    let groups: Vec<String> =
        eps.iter().map(|e| e.1.clone()).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    let mut info_no = 0;
    for g in groups {
        let mut combos: Vec<(String, String)> = Vec::new();
        for e in eps.iter().filter(|e| e.1 == g) {
            let k = (e.2.clone(), e.3.clone());
            if !combos.contains(&k) {
                combos.push(k);
            }
        }
        let rel = format!("{g}/part-00000.parquet");
        let mut file: Option<ParquetFile> = None;
        for (akr, scene) in combos {
            let members: Vec<&(i64, String, String, String, usize, f64, String)> =
                eps.iter().filter(|e| e.1 == g && e.2 == akr && e.3 == scene).collect();
            let trajs: Vec<Replay<'_>> = members
                .iter()
                .map(|e| {
                    (held.get(&e.0).cloned().unwrap_or_default(), states.get(&e.0).map(|v| v.as_slice()).unwrap_or(&[]))
                })
                .collect();
            let akr_dir = dir.join(&akr).parent().map(Path::to_path_buf).unwrap_or_default();
            let (b, rec) =
                render_trajectories(gpu, shots, seed, &akr_dir, &dir.join(&scene), &members[0].6, &trajs, members[0].5)
                    .map(|r| (r.rows, r.record))
                    .map_err(|e| bad(e.to_string()))?;
            let info = out.join(format!("info/{info_no:03}.json"));
            info_no += 1;
            std::fs::create_dir_all(info.parent().expect("parent")).map_err(|e| io(&info, e))?;
            std::fs::write(
                &info,
                serde_json::to_vec_pretty(&serde_json::json!({ "akr_urdf": akr, "scene_file": scene, "render": rec }))
                    .expect("json"),
            )
            .map_err(|e| io(&info, e))?;
            let tr = b
                .column_by_name("trajectory")
                .and_then(|a| a.as_any().downcast_ref::<arrow_array::Int32Array>().cloned())
                .expect("render rows have trajectory");
            let ep: Vec<i64> = tr.iter().map(|k| members[k.unwrap_or(0) as usize].0).collect();
            let mut c2: Vec<(&str, ArrayRef)> = vec![("episode_index", Arc::new(Int64Array::from(ep)))];
            for (name, ..) in cols.iter().skip(1) {
                c2.push((name, b.column_by_name(name).cloned().expect("render columns")));
            }
            let nb = batch(c2);
            if file.is_none() {
                file = Some(ParquetFile::create(
                    &out.join(&rel),
                    &nb.schema(),
                    vec![("automoma.columns".into(), columns_json(&cols))],
                    1,
                )?);
            }
            file.as_mut().expect("open").write(&nb)?;
        }
        if let Some(f) = file {
            let (rows, bytes) = f.close()?;
            files.push(FileEntry { path: rel, rows, bytes, of: g.clone() });
        }
    }
    Ok(files)
}
