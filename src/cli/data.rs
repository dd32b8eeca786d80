//! `verify`, `inspect` and `render`: commands on a finished dataset or release.

use super::{BadInput, Cli};
use crate::outputs::{dataset, release, rerender};
use crate::stages::render::RenderSettings;
use std::path::Path;
use std::process::ExitCode;

pub(super) fn verify(dir: &Path, format: super::VerifyFormat) -> anyhow::Result<ExitCode> {
    match format {
        super::VerifyFormat::Lerobot => return verify_lerobot(dir),
        super::VerifyFormat::Hdf5 | super::VerifyFormat::Zarr => return verify_policy(dir, format),
        super::VerifyFormat::Release => {}
    }
    let (m, problems) = release::verify(dir).map_err(|e| BadInput(e.to_string()))?;
    for p in &problems {
        println!("{}: {p}", dir.display());
    }
    if problems.is_empty() {
        println!("{}: ok, {} files match the manifest ({}, {})", dir.display(), m.files.len(), m.pipeline, m.tool);
        Ok(ExitCode::SUCCESS)
    } else {
        println!("{}: {} problems", dir.display(), problems.len());
        Ok(ExitCode::from(1))
    }
}

/// `verify --format lerobot`: the LeRobot dataset at `dir`, or each under `dir/lerobot/`.
fn verify_lerobot(dir: &Path) -> anyhow::Result<ExitCode> {
    let roots: Vec<std::path::PathBuf> = if dir.join("meta/info.json").is_file() {
        vec![dir.to_path_buf()]
    } else {
        let mut v: Vec<_> = ["lerobot", "lerobot_v21"]
            .iter()
            .flat_map(|f| std::fs::read_dir(dir.join(f)).into_iter().flatten().flatten())
            .map(|e| e.path())
            .filter(|p| p.join("meta/info.json").is_file())
            .collect();
        v.sort();
        v
    };
    if roots.is_empty() {
        return Err(BadInput(format!(
            "{}: expected a LeRobot dataset (meta/info.json) or a dataset with lerobot/<group>/ or lerobot_v21/<group>/",
            dir.display()
        ))
        .into());
    }
    report(&roots, |root| {
        let r = crate::outputs::lerobot::verify::verify(root).map_err(|e| BadInput(e.to_string()))?;
        Ok((r.problems, format!("LeRobot {}, {} episodes, {} frames", r.version, r.episodes, r.frames)))
    })
}

/// Prints each root's problems and verdict (`ok` or `N problems`, then what `check` found);
/// exit 1 when any has a problem.
fn report(
    roots: &[std::path::PathBuf],
    check: impl Fn(&Path) -> anyhow::Result<(Vec<String>, String)>,
) -> anyhow::Result<ExitCode> {
    let mut bad = 0;
    for root in roots {
        let (problems, found) = check(root)?;
        for p in &problems {
            println!("{}: {p}", root.display());
        }
        bad += problems.len();
        let verdict = if problems.is_empty() { "ok".to_string() } else { format!("{} problems", problems.len()) };
        println!("{}: {verdict}, {found}", root.display());
    }
    Ok(if bad == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

/// `verify --format hdf5|zarr`: a robomimic file or DP3 store at `dir`, or each under
/// `dir/hdf5/` or `dir/zarr/`.
fn verify_policy(dir: &Path, format: super::VerifyFormat) -> anyhow::Result<ExitCode> {
    let (folder, ext, what) = match format {
        super::VerifyFormat::Hdf5 => ("hdf5", "hdf5", "robomimic HDF5"),
        _ => ("zarr", "zarr", "DP3 zarr"),
    };
    let is_one = |p: &Path| p.extension().is_some_and(|e| e == ext) && (p.is_file() || p.join(".zgroup").is_file());
    let roots: Vec<std::path::PathBuf> = if is_one(dir) {
        vec![dir.to_path_buf()]
    } else {
        let mut v: Vec<_> = std::fs::read_dir(dir.join(folder))
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| is_one(p))
            .collect();
        v.sort();
        v
    };
    if roots.is_empty() {
        return Err(BadInput(format!(
            "{}: expected a .{ext} {what} or a dataset with {folder}/<group>.{ext}",
            dir.display()
        ))
        .into());
    }
    report(&roots, |root| {
        Ok(match format {
            super::VerifyFormat::Hdf5 => {
                let r = crate::outputs::hdf5::verify(root);
                (r.problems, format!("{what}, {} demos, {} samples", r.demos, r.frames))
            }
            _ => {
                let r = crate::outputs::zarr::verify(root);
                (r.problems, format!("{what}, {} episodes, {} frames", r.episodes, r.frames))
            }
        })
    })
}

pub(super) fn inspect(dir: &Path, json: bool) -> anyhow::Result<ExitCode> {
    let s = release::inspect(dir).map_err(|e| BadInput(e.to_string()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print!("{}", release::summary_text(&s));
    }
    Ok(ExitCode::SUCCESS)
}

pub(super) fn render(cli: &Cli, dir: &Path, cameras: &Path, out: Option<&Path>, seed: u64) -> anyhow::Result<ExitCode> {
    let text = std::fs::read_to_string(cameras).map_err(|e| BadInput(format!("{}: {e}", cameras.display())))?;
    let settings: RenderSettings =
        toml::from_str(&text).map_err(|e| BadInput(format!("{}: {}", cameras.display(), e.to_string().trim())))?;
    if settings.cameras.is_empty() || settings.stride == 0 || settings.points == 0 {
        return Err(BadInput(format!(
            "{}: expected at least one [[cameras]], stride and points at least 1",
            cameras.display()
        ))
        .into());
    }
    let stem = cameras.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "cameras".into());
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| dir.join(format!("renders-{stem}")));
    dataset::read_card(dir).map_err(|e| BadInput(e.to_string()))?;
    let gpu = crate::planning::gpu::Gpu::new(true)?;
    // Stills only: clips of a finished dataset would need its LeRobot exports rewritten.
    let stills = crate::outputs::render::rig::Shots { video: None, ..settings.shots() };
    let files = rerender::rerender(dir, &stills, seed, &out, &gpu)?;
    let rows: u64 = files.iter().map(|f| f.rows).sum();
    if !cli.quiet {
        eprintln!("{}: {rows} images per camera set rendered on {} into {}", dir.display(), gpu.adapter, out.display());
    }
    Ok(ExitCode::SUCCESS)
}
