//! Loading and checking a pipeline file into a [`Spec`].

use super::ctx::{Ctx, check_name};
use super::paths::{normalise, project_root_of, shared_root_of};
use super::schema::RawPipeline;
use super::tasks::{Known, tasks};
use super::{Object, ObjectSource, PipelineError, Robot, Scene, SceneSource, Settings, Spec};
use std::collections::BTreeMap;
use std::path::Path;

/// An object or scene table: its members by name, and its families with their members in order.
type Families<T> = (BTreeMap<String, T>, BTreeMap<String, Vec<String>>);

impl Spec {
    /// Loads and checks a pipeline file (its asset files are checked by [`Spec::check_assets`]).
    pub fn load(file: &Path) -> Result<Spec, PipelineError> {
        let text =
            std::fs::read_to_string(file).map_err(|e| PipelineError::Read { file: file.to_path_buf(), source: e })?;
        Spec::parse(file, &text)
    }

    /// Reads and checks the asset files the pipeline names, and its tasks against them
    /// (`super::assets`). Call it once the paths those files reference are confined (the plan
    /// does): it reads them.
    pub fn check_assets(&self) -> Result<(), PipelineError> {
        super::assets::check(self)
    }

    /// Checks pipeline `text` as if read from `file` (which locates relative paths).
    pub(crate) fn parse(file: &Path, text: &str) -> Result<Spec, PipelineError> {
        let abs_file = std::path::absolute(file).unwrap_or_else(|_| file.to_path_buf());
        let dir = abs_file.parent().map(Path::to_path_buf).unwrap_or_default();
        let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
        let project_root = project_root_of(&dir.join("x"));
        let shared_root = shared_root_of(&project_root);
        let ctx =
            Ctx { file, text, dir: dir.clone(), project_root: project_root.clone(), shared_root: shared_root.clone() };

        let raw: RawPipeline = toml::from_str(text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            ctx.err(span, e.message().trim().to_string())
        })?;

        let name = raw.pipeline.name.get_ref().clone();
        check_name(&ctx, "pipeline", &name, raw.pipeline.name.span())?;
        let output = match &raw.pipeline.output {
            Some(o) => {
                let p = Path::new(o.get_ref());
                let joined = resolved(&normalise(&dir.join(p)));
                if p.is_absolute() || !joined.starts_with(&project_root) || joined == project_root {
                    return Err(ctx.err(
                        o.span(),
                        format!(
                            "pipeline.output: expected a relative path to a folder inside the project ({}), found `{}`{}",
                            project_root.display(),
                            o.get_ref(),
                            if p.is_absolute() { String::new() } else { format!(" (it resolves to {})", joined.display()) }
                        ),
                    ));
                }
                joined
            }
            None => resolved(&project_root.join("out").join(&name)),
        };

        let robots = robots(&ctx, &raw)?;
        let (objects, object_families) = objects(&ctx, &raw)?;
        let (scenes, scene_families) = scenes(&ctx, &raw, &objects, &object_families)?;
        let settings = Settings {
            spheres: raw.spheres,
            esdf: raw.esdf,
            ik: raw.ik,
            trajopt: raw.trajopt,
            render: raw.render,
            dataset: raw.dataset,
        };
        check_settings(&ctx, &settings)?;
        let known = Known {
            robots: &robots,
            objects: &objects,
            scenes: &scenes,
            object_families: &object_families,
            scene_families: &scene_families,
        };
        let (tasks, sequences) = tasks(&ctx, &raw.tasks, &known)?;

        Ok(Spec {
            file: abs_file,
            project_root,
            shared_root,
            name,
            seed: raw.pipeline.seed,
            output,
            robots,
            objects,
            scenes,
            scene_families,
            tasks,
            sequences,
            settings,
        })
    }
}

/// The `[robots]` table.
fn robots(ctx: &Ctx<'_>, raw: &RawPipeline) -> Result<BTreeMap<String, Robot>, PipelineError> {
    let mut robots = BTreeMap::new();
    for (n, r) in &raw.robots {
        check_name(ctx, "robot", n, r.span())?;
        let description = ctx.path(&format!("robots.{n}.description"), &r.get_ref().description)?;
        robots.insert(n.clone(), Robot { description, place: ctx.place(&r.span()) });
    }
    Ok(robots)
}

/// Most members of an object or scene family.
pub(crate) const MAX_FAMILY: u32 = 1000;
/// The range of an object's uniform scale.
const MIN_SCALE: f64 = 0.1;
const MAX_SCALE: f64 = 10.0;

/// Objects and object families (the `[objects]` table), each checked.
fn objects(ctx: &Ctx<'_>, raw: &RawPipeline) -> Result<Families<Object>, PipelineError> {
    let mut objects = BTreeMap::new();
    let mut object_families: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (n, o) in &raw.objects {
        check_name(ctx, "object", n, o.span())?;
        let ro = o.get_ref();
        let given: Vec<&str> = [
            ("urdf", ro.urdf.is_some()),
            ("from", ro.from.is_some()),
            ("generator", ro.generator.is_some()),
            ("mesh", ro.mesh.is_some()),
        ]
        .into_iter()
        .filter(|x| x.1)
        .map(|x| x.0)
        .collect();
        if given.len() != 1 {
            return Err(ctx.err(
                o.span(),
                format!("objects.{n}: expected exactly one of `urdf = \"...\"`, `from = \"<object>\"`, `generator = \"<family>\"` or `mesh = \"...\"`, found {}", if given.is_empty() { "none".into() } else { given.join(" and ") }),
            ));
        }
        if let (Some(p), None) = (&ro.params, &ro.generator) {
            return Err(ctx.err(
                p.span(),
                format!("objects.{n}.params: only a generated object (`generator = ...`) takes parameters"),
            ));
        }
        if let (Some(c), None) = (&ro.count, &ro.generator) {
            return Err(ctx.err(
                c.span(),
                format!("objects.{n}.count: only a generated object (`generator = ...`) comes in families"),
            ));
        }
        let scale = match &ro.scale {
            Some(s) => {
                let v = *s.get_ref();
                if !(v.is_finite() && (MIN_SCALE..=MAX_SCALE).contains(&v)) {
                    return Err(
                        ctx.err(s.span(), format!("objects.{n}.scale: expected {MIN_SCALE} to {MAX_SCALE}, found {v}"))
                    );
                }
                v
            }
            None => 1.0,
        };
        let grasps = ro.grasps.as_ref().map(|g| ctx.path(&format!("objects.{n}.grasps"), g)).transpose()?;
        let place = ctx.place(&o.span());
        let mut push = |name: String, source: ObjectSource| {
            objects.insert(name, Object { source, scale, grasps: grasps.clone(), place });
        };
        if let Some(u) = &ro.urdf {
            push(n.clone(), ObjectSource::Urdf(ctx.path(&format!("objects.{n}.urdf"), u)?));
        } else if let Some(m) = &ro.mesh {
            push(n.clone(), ObjectSource::Mesh(ctx.path(&format!("objects.{n}.mesh"), m)?));
        } else if let Some(f) = &ro.from {
            if !raw.objects.contains_key(f.get_ref()) {
                return Err(ctx.err(f.span(), format!("objects.{n}.from: no object named `{}`", f.get_ref())));
            }
            push(n.clone(), ObjectSource::From(f.get_ref().clone()));
        } else if let Some(g) = &ro.generator {
            let table = ro.params.as_ref().map(|p| p.get_ref().clone()).unwrap_or_default();
            let params_span = ro.params.as_ref().map(|p| p.span()).unwrap_or_else(|| g.span());
            let bad_params = |e: String| ctx.err(params_span.clone(), format!("objects.{n}.params: {e}"));
            let params = if let Ok(f) = crate::world::procgen::Family::from_name(g.get_ref()) {
                let p: crate::world::procgen::Params = toml::Value::Table(table)
                    .try_into()
                    .map_err(|e: toml::de::Error| bad_params(e.message().to_string()))?;
                p.resolve(f, ro.seed.unwrap_or(0)).map_err(|e| bad_params(e.to_string()))?;
                serde_json::to_value(&p).expect("params serialise")
            } else if crate::world::rigid::RigidFamily::from_name(g.get_ref())
                .is_ok_and(|f| f != crate::world::rigid::RigidFamily::Mesh)
            {
                let family = crate::world::rigid::RigidFamily::from_name(g.get_ref()).expect("checked above");
                let p: crate::world::rigid::RigidParams = toml::Value::Table(table)
                    .try_into()
                    .map_err(|e: toml::de::Error| bad_params(e.message().to_string()))?;
                // The given parameters are checked against the family's ranges now, not at build time.
                crate::world::rigid::Rigid::generate(n, family, &p, ro.seed.unwrap_or(0))
                    .map_err(|e| bad_params(e.to_string()))?;
                serde_json::to_value(&p).expect("params serialise")
            } else {
                let families: Vec<&str> = crate::world::procgen::Family::ALL
                    .iter()
                    .map(|f| f.name())
                    .chain(["box", "can", "bottle", "mug", "bowl"])
                    .collect();
                return Err(ctx.err(
                    g.span(),
                    format!(
                        "objects.{n}.generator: unknown generator `{}` (expected one of: {})",
                        g.get_ref(),
                        families.join(", ")
                    ),
                ));
            };
            let seed = ro.seed.unwrap_or(0);
            match &ro.count {
                None => push(n.clone(), ObjectSource::Generated { generator: g.get_ref().clone(), params, seed }),
                Some(c) => {
                    let count = *c.get_ref();
                    if !(1..=MAX_FAMILY).contains(&count) {
                        return Err(
                            ctx.err(c.span(), format!("objects.{n}.count: expected 1 to {MAX_FAMILY}, found {count}"))
                        );
                    }
                    let mut members = Vec::new();
                    for i in 1..=count {
                        let m = format!("{n}-{i}");
                        if raw.objects.contains_key(&m) {
                            return Err(ctx.err(
                                c.span(),
                                format!("objects.{n}.count: member `{m}` clashes with an object of that name"),
                            ));
                        }
                        push(
                            m.clone(),
                            ObjectSource::Generated {
                                generator: g.get_ref().clone(),
                                params: params.clone(),
                                seed: seed.wrapping_add(i as u64 - 1),
                            },
                        );
                        members.push(m);
                    }
                    object_families.insert(n.clone(), members);
                }
            }
        }
    }
    Ok((objects, object_families))
}

/// Scenes and scene families (the `[scenes]` table); a generated scene's objects must exist.
fn scenes(
    ctx: &Ctx<'_>,
    raw: &RawPipeline,
    objects: &BTreeMap<String, Object>,
    object_families: &BTreeMap<String, Vec<String>>,
) -> Result<Families<Scene>, PipelineError> {
    let mut scenes = BTreeMap::new();
    let mut scene_families: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (n, s) in &raw.scenes {
        check_name(ctx, "scene", n, s.span())?;
        let rs = s.get_ref();
        let place = ctx.place(&s.span());
        match (&rs.file, &rs.generator) {
            (Some(f), None) => {
                for (field, set) in [
                    ("seed", rs.seed.is_some()),
                    ("count", rs.count.is_some()),
                    ("confinement", rs.confinement.is_some()),
                    ("objects", rs.objects.is_some()),
                    ("wall_mount_m", rs.wall_mount_m.is_some()),
                ] {
                    if set {
                        return Err(ctx.err(
                            s.span(),
                            format!(
                                "scenes.{n}.{field}: only a generated scene (`generator = \"kitchen\"`) takes `{field}`"
                            ),
                        ));
                    }
                }
                let file = ctx.path(&format!("scenes.{n}.file"), f)?;
                scenes.insert(n.clone(), Scene { source: SceneSource::File(file), place });
            }
            (None, Some(g)) => {
                if g.get_ref() != "kitchen" {
                    return Err(ctx.err(
                        g.span(),
                        format!("scenes.{n}.generator: unknown scene generator `{}` (expected `kitchen`)", g.get_ref()),
                    ));
                }
                let count = rs.count.as_ref().map(|c| *c.get_ref()).unwrap_or(1);
                if !(1..=MAX_FAMILY).contains(&count) {
                    return Err(ctx.err(
                        rs.count.as_ref().map(|c| c.span()).unwrap_or(s.span()),
                        format!("scenes.{n}.count: expected 1 to {MAX_FAMILY}, found {count}"),
                    ));
                }
                let (c0, c1) = match &rs.confinement {
                    None => (0.5, 0.5),
                    Some(c) => match c.get_ref().0.as_slice() {
                        [v] => (*v, *v),
                        [a, b] => (*a, *b),
                        _ => {
                            return Err(ctx
                                .err(c.span(), format!("scenes.{n}.confinement: expected a number or [first, last]")));
                        }
                    },
                };
                if ![c0, c1].iter().all(|c| (0.0..=1.0).contains(c)) {
                    let span = rs.confinement.as_ref().map(|c| c.span()).unwrap_or(s.span());
                    return Err(ctx.err(
                        span,
                        format!(
                            "scenes.{n}.confinement: expected values in [0, 1] (0 open, 1 tight), found {c0}, {c1}"
                        ),
                    ));
                }
                let wall_mount_m = rs.wall_mount_m.unwrap_or(1.0);
                if !(0.3..=2.0).contains(&wall_mount_m) {
                    return Err(ctx.err(
                        s.span(),
                        format!("scenes.{n}.wall_mount_m: expected 0.3 to 2.0 m, found {wall_mount_m}"),
                    ));
                }
                let embeds: Vec<(String, crate::world::kitchen::Mount)> = rs
                    .objects
                    .as_ref()
                    .map(|o| o.get_ref().iter().map(|(k, v)| (k.clone(), *v)).collect())
                    .unwrap_or_default();
                for (o, _) in &embeds {
                    if !objects.contains_key(o) && !object_families.contains_key(o) {
                        let span = rs.objects.as_ref().map(|o| o.span()).unwrap_or(s.span());
                        return Err(
                            ctx.err(span, format!("scenes.{n}.objects: no object or object family named `{o}`"))
                        );
                    }
                }
                let seed = rs.seed.unwrap_or(0);
                let mut members = Vec::new();
                for i in 1..=count {
                    let m = if rs.count.is_some() { format!("{n}-{i}") } else { n.clone() };
                    let t = if count > 1 { (i - 1) as f64 / (count - 1) as f64 } else { 0.0 };
                    // Member i of a scene family embeds member i (cyclically) of an object family.
                    let objs = embeds
                        .iter()
                        .map(|(o, mount)| match object_families.get(o) {
                            Some(ms) => (ms[(i as usize - 1) % ms.len()].clone(), *mount),
                            None => (o.clone(), *mount),
                        })
                        .collect();
                    let source = SceneSource::Kitchen {
                        seed: seed.wrapping_add(i as u64 - 1),
                        confinement: c0 + (c1 - c0) * t,
                        wall_mount_m,
                        objects: objs,
                    };
                    if rs.count.is_some() && raw.scenes.contains_key(&m) {
                        return Err(ctx.err(
                            s.span(),
                            format!("scenes.{n}.count: member `{m}` clashes with a scene of that name"),
                        ));
                    }
                    scenes.insert(m.clone(), Scene { source, place });
                    members.push(m);
                }
                if rs.count.is_some() {
                    scene_families.insert(n.clone(), members);
                }
            }
            _ => {
                return Err(ctx.err(
                    s.span(),
                    format!("scenes.{n}: expected exactly one of `file = \"...\"` or `generator = \"kitchen\"`"),
                ));
            }
        }
    }
    Ok((scenes, scene_families))
}

fn check_settings(ctx: &Ctx<'_>, s: &Settings) -> Result<(), PipelineError> {
    // Settings tables have no spans of their own (they deserialise with defaults): an error
    // points at the key's line in its table, found by text search (else at the table header).
    let tables: [(&str, Vec<crate::stages::Bound>); 6] = [
        ("spheres", s.spheres.bounds()),
        ("esdf", s.esdf.bounds()),
        ("ik", s.ik.bounds()),
        ("trajopt", s.trajopt.bounds()),
        ("render", s.render.bounds()),
        ("dataset", s.dataset.bounds()),
    ];
    for (table, bounds) in &tables {
        for b in bounds {
            b.check()
                .map_err(|m| ctx.err(key_span(ctx.text, &format!("[{table}]"), 0, b.key), format!("{table}.{m}")))?;
        }
    }
    let budgets = [("esdf", s.esdf.budget()), ("trajopt", s.trajopt.budget())];
    for (table, r) in budgets {
        r.map_err(|m| ctx.err(key_span(ctx.text, &format!("[{table}]"), 0, ""), format!("{table}: {m}")))?;
    }
    if (s.dataset.fps * s.trajopt.dt_s - 1.0).abs() > 1e-9 {
        return Err(ctx.err(
            key_span(ctx.text, "[dataset]", 0, "fps"),
            format!("dataset.fps: expected 1 / trajopt.dt_s = {} (the dataset stores the planner's samples as they are), found {}", 1.0 / s.trajopt.dt_s, s.dataset.fps),
        ));
    }
    if let Some([lo, hi]) = s.render.crop_m
        && !(lo.iter().chain(&hi).all(|v| v.is_finite() && v.abs() <= 1000.0) && (0..3).all(|k| lo[k] < hi[k]))
    {
        return Err(ctx.err(
            key_span(ctx.text, "[render]", 0, "crop_m"),
            format!("render.crop_m: expected [[x, y, z], [x, y, z]] with each low below its high, within 1000 m, found {:?}", [lo, hi]),
        ));
    }
    if s.dataset.formats.contains(&crate::stages::dataset::Format::Zarr) && !(s.render.enabled && s.render.stride == 1)
    {
        return Err(ctx.err(
            key_span(ctx.text, "[dataset]", 0, "formats"),
            format!("dataset.formats: \"zarr\" (DP3's point clouds) needs a cloud at every frame: expected [render] enabled with stride = 1, found {}", if s.render.enabled { format!("stride = {}", s.render.stride) } else { "enabled = false".into() }),
        ));
    }
    if s.render.video && s.render.enabled && !crate::stages::render::video_frame_rate_ok(s.dataset.fps) {
        return Err(ctx.err(
            key_span(ctx.text, "[render]", 0, "video"),
            format!("render.video: expected a dataset.fps that is a multiple of 0.001 (video frames start at k / fps exactly), found {}", s.dataset.fps),
        ));
    }
    let mut names = std::collections::BTreeSet::new();
    for (k, c) in s.render.cameras.iter().enumerate() {
        let at = |key: &str| key_span(ctx.text, "[[render.cameras]]", k, key);
        let bad = |key: &str, m: String| Err(ctx.err(at(key), format!("render.cameras `{}`: {m}", c.name)));
        if !names.insert(&c.name) {
            return bad("name", "a camera of that name is already defined".into());
        }
        if c.name.is_empty() || !c.name.chars().all(|ch| ch.is_ascii_alphanumeric() || "_-".contains(ch)) {
            return bad("name", "names use letters, digits, _ and -".into());
        }
        for b in crate::stages::render::RenderSettings::camera_bounds(c) {
            if let Err(m) = b.check() {
                return bad(b.key, m);
            }
        }
        let (w, h) = (c.width.unwrap_or(s.render.width), c.height.unwrap_or(s.render.height));
        if s.render.video && s.render.enabled && (!w.is_multiple_of(2) || !h.is_multiple_of(2)) {
            // The odd size's line: the camera's own, else `[render]`'s (the defaults' cameras
            // are not in the file).
            let key = if w.is_multiple_of(2) { "height" } else { "width" };
            let own = if key == "width" { c.width.is_some() } else { c.height.is_some() };
            let span = if own { at(key) } else { key_span(ctx.text, "[render]", 0, key) };
            let m = format!(
                "expected an even width and height with `[render] video = true` (4:2:0 video), found {w} x {h}"
            );
            return Err(ctx.err(span, format!("render.cameras `{}`: {m}", c.name)));
        }
    }
    Ok(())
}

/// The span of `key`'s line in the `occurrence`-th table whose header is `header` (`[esdf]`,
/// `[[render.cameras]]`), else of that header, else of the first `header` text, else the start.
fn key_span(text: &str, header: &str, occurrence: usize, key: &str) -> std::ops::Range<usize> {
    let mut from = 0;
    let mut found = None;
    for _ in 0..=occurrence {
        match text[from..].find(header) {
            Some(i) => {
                found = Some(from + i);
                from += i + header.len();
            }
            None => break,
        }
    }
    let Some(h) = found else { return 0..0 };
    let body_start = h + header.len();
    let body_end = text[body_start..].find("\n[").map(|i| body_start + i + 1).unwrap_or(text.len());
    let mut off = body_start;
    for line in text[body_start..body_end].split_inclusive('\n') {
        let t = line.trim_start();
        if !key.is_empty() && t.starts_with(key) && t[key.len()..].trim_start().starts_with('=') {
            let at = off + (line.len() - t.len());
            return at..at + key.len();
        }
        off += line.len();
    }
    h..h + header.len()
}

/// `p` with its longest existing ancestor's symlinks resolved (the rest does not exist yet, so
/// it holds none), so that a containment check sees where writes will land.
fn resolved(p: &Path) -> std::path::PathBuf {
    let mut rest = Vec::new();
    let mut at = p;
    loop {
        if let Ok(c) = std::fs::canonicalize(at) {
            return rest.iter().rev().fold(c, |acc: std::path::PathBuf, part| acc.join(part));
        }
        match (at.parent(), at.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                at = parent;
            }
            _ => return p.to_path_buf(),
        }
    }
}
