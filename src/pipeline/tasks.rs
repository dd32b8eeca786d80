//! Task matrices expanded into tasks (robot x object x scene x goal or surface) and sequences
//! (robot x scene, one task per step), with distinct ids.

use super::ctx::{Ctx, check_name};
use super::schema::{OneOrMany, RawStep, RawTask};
use super::{Object, ObjectState, PipelineError, Place, Robot, Scene, Sequence, Task, TaskKind, fmt_state};
use std::collections::{BTreeMap, HashSet};
use std::ops::Range;
use toml::Spanned;

/// What a sequence's steps may name.
pub(super) struct Known<'a> {
    pub(crate) robots: &'a BTreeMap<String, Robot>,
    pub(crate) objects: &'a BTreeMap<String, Object>,
    pub(crate) scenes: &'a BTreeMap<String, Scene>,
    pub(crate) object_families: &'a BTreeMap<String, Vec<String>>,
    pub(crate) scene_families: &'a BTreeMap<String, Vec<String>>,
}

/// One checked step of a sequence.
struct CheckedStep {
    kind: TaskKind,
    object: String,
    joint: String,
    handle: String,
    start: f64,
    goal: f64,
    to: Option<String>,
    place: Place,
}

/// The most tasks a pipeline may expand to (each is an IK, a trajectory and a render artefact).
pub(crate) const MAX_TASKS: usize = 100_000;

/// Expands every task matrix of `[[tasks]]` into tasks and sequences.
pub(super) fn tasks(
    ctx: &Ctx<'_>,
    raw: &[Spanned<RawTask>],
    known: &Known<'_>,
) -> Result<(Vec<Task>, Vec<Sequence>), PipelineError> {
    let mut tasks = Vec::new();
    let mut sequences = Vec::new();
    let mut ids = HashSet::new();
    for (ti, t) in raw.iter().enumerate() {
        let span = t.span();
        let t = t.get_ref();
        if t.kind == TaskKind::Sequence {
            sequence(ctx, ti, t, span, known, &mut tasks, &mut sequences, &mut ids)?;
            continue;
        }
        task(ctx, ti, t, span, known, &mut tasks, &mut ids)?;
    }
    Ok((tasks, sequences))
}

/// Checks and expands one task matrix (`open`, `close` or `pick_place`): one task per robot,
/// object, scene that may place it, and goal (or target surface).
fn task(
    ctx: &Ctx<'_>,
    ti: usize,
    t: &RawTask,
    span: Range<usize>,
    known: &Known<'_>,
    tasks: &mut Vec<Task>,
    ids: &mut HashSet<String>,
) -> Result<(), PipelineError> {
    let Known { robots, objects, scenes, object_families, scene_families } = known;
    if let Some(s) = &t.steps {
        return Err(ctx.err(s.span(), format!("tasks[{ti}].steps: only `sequence` tasks have steps")));
    }
    let object = t
        .object
        .as_ref()
        .ok_or_else(|| ctx.err(span.clone(), format!("tasks[{ti}]: `{}` tasks need `object`", t.kind.name())))?;
    let base = match &t.name {
        Some(n) => {
            check_name(ctx, "task", n.get_ref(), n.span())?;
            n.get_ref().clone()
        }
        None => format!("{}-{}", t.kind.name(), t.joint.as_deref().unwrap_or("body")),
    };
    let (joint, handle, goals, targets) = kind_fields(ctx, ti, t, &span)?;
    let check_refs =
        |field: &str, list: &Spanned<OneOrMany<String>>, known: &dyn Fn(&str) -> bool, defined: Vec<&String>| {
            for v in &list.get_ref().0 {
                if !known(v) {
                    let defined: Vec<&str> = defined.iter().map(|s| s.as_str()).collect();
                    return Err(ctx.err(
                        list.span(),
                        format!(
                            "tasks[{ti}].{field}: no {field} named `{v}` (defined: {})",
                            if defined.is_empty() { "none".to_string() } else { defined.join(", ") }
                        ),
                    ));
                }
            }
            Ok(())
        };
    check_refs("robot", &t.robot, &|v| robots.contains_key(v), robots.keys().collect())?;
    // Families count as names; the error lists families, not their members.
    let listed = |all: Vec<&String>, fams: &BTreeMap<String, Vec<String>>| -> Vec<String> {
        let members: HashSet<&String> = fams.values().flatten().collect();
        all.into_iter()
            .filter(|n| !members.contains(n))
            .cloned()
            .chain(fams.keys().map(|k| format!("{k} (family of {})", fams[k].len())))
            .collect()
    };
    let (obj_names, scene_names) =
        (listed(objects.keys().collect(), object_families), listed(scenes.keys().collect(), scene_families));
    check_refs(
        "object",
        object,
        &|v| objects.contains_key(v) || object_families.contains_key(v),
        obj_names.iter().collect(),
    )?;
    check_refs(
        "scene",
        &t.scene,
        &|v| scenes.contains_key(v) || scene_families.contains_key(v),
        scene_names.iter().collect(),
    )?;
    let members = |list: &OneOrMany<String>, fams: &BTreeMap<String, Vec<String>>| -> Vec<String> {
        list.0.iter().flat_map(|n| fams.get(n).cloned().unwrap_or_else(|| vec![n.clone()])).collect()
    };
    let (task_objects, task_scenes) =
        (members(object.get_ref(), object_families), members(t.scene.get_ref(), scene_families));
    let start = t.start.as_ref().map(|s| *s.get_ref()).unwrap_or(0.0);
    if let Some(s) = &t.start
        && !start.is_finite()
    {
        return Err(ctx.err(s.span(), format!("tasks[{ti}].start: expected a finite number")));
    }
    if t.kind == TaskKind::PickPlace {
        for o in &task_objects {
            if !objects[o].is_rigid() {
                return Err(ctx.err(object.span(), format!("tasks[{ti}].object: `{o}` is not a rigid object (pick_place takes a generator box, can, bottle, mug or bowl, or a `mesh`)")));
            }
        }
    }
    let place = ctx.place(&span);
    let before = tasks.len();
    for r in &t.robot.get_ref().0 {
        for o in &task_objects {
            // A generated scene pairs only with the objects it embeds.
            for s in task_scenes.iter().filter(|s| scenes[*s].may_place(o)) {
                for (&g, to) in goals.iter().flat_map(|g| targets.iter().map(move |to| (g, to))) {
                    let last = match to {
                        Some(to) => format!("to={to}"),
                        None => fmt_state(g),
                    };
                    let id = format!("{base}/{r}/{o}/{s}/{last}");
                    if !ids.insert(id.clone()) {
                        return Err(ctx.err(
                            span.clone(),
                            format!("tasks[{ti}]: task `{id}` is already defined by an earlier entry"),
                        ));
                    }
                    if tasks.len() >= MAX_TASKS {
                        return Err(ctx.err(
                            span.clone(),
                            format!("tasks[{ti}]: the task matrices expand to more than {MAX_TASKS} tasks; split the pipeline into several"),
                        ));
                    }
                    tasks.push(Task {
                        id,
                        kind: t.kind,
                        robot: r.clone(),
                        object: o.clone(),
                        scene: s.clone(),
                        joint: joint.clone(),
                        handle: handle.clone(),
                        start,
                        goal: g,
                        to: to.clone(),
                        place,
                        part_of: None,
                        world: Vec::new(),
                    });
                }
            }
        }
    }
    if tasks.len() == before {
        return Err(ctx.err(span, format!("tasks[{ti}]: no scene of the task places any of its objects (a generated scene places the objects in its `objects` table)")));
    }
    Ok(())
}

/// What each kind of task needs, and what it may not have: its joint, handle, goals (joint
/// states) and target surfaces (pick and place), the last two the matrix's dimensions.
type KindFields = (String, String, Vec<f64>, Vec<Option<String>>);

fn kind_fields(ctx: &Ctx<'_>, ti: usize, t: &RawTask, span: &Range<usize>) -> Result<KindFields, PipelineError> {
    Ok(match t.kind {
        TaskKind::Open | TaskKind::Close => {
            let missing = |f: &str| ctx.err(span.clone(), format!("tasks[{ti}]: `{}` tasks need `{f}`", t.kind.name()));
            if let Some(to) = &t.to {
                return Err(
                    ctx.err(to.span(), format!("tasks[{ti}].to: only `pick_place` tasks have a target surface"))
                );
            }
            let goal = t.goal.as_ref().ok_or_else(|| missing("goal"))?;
            for g in &goal.get_ref().0 {
                if !g.is_finite() {
                    return Err(ctx.err(goal.span(), format!("tasks[{ti}].goal: expected finite numbers")));
                }
            }
            (
                t.joint.clone().ok_or_else(|| missing("joint"))?,
                t.handle.clone().ok_or_else(|| missing("handle"))?,
                goal.get_ref().0.clone(),
                vec![None],
            )
        }
        TaskKind::PickPlace => {
            let to = t.to.as_ref().ok_or_else(|| {
                ctx.err(
                    span.clone(),
                    format!("tasks[{ti}]: `pick_place` tasks need `to` (the surface to place the object on)"),
                )
            })?;
            if t.joint.is_some() || t.goal.is_some() || t.start.is_some() {
                return Err(ctx.err(span.clone(), format!("tasks[{ti}]: `pick_place` tasks have no `joint`, `start` or `goal` (they move the whole object to `to`)")));
            }
            for n in &to.get_ref().0 {
                check_name(ctx, "surface", n, to.span())?;
            }
            (
                "".into(),
                t.handle.clone().unwrap_or_else(|| "body".into()),
                vec![0.0],
                to.get_ref().0.iter().cloned().map(Some).collect(),
            )
        }
        TaskKind::Sequence => unreachable!("sequences are expanded above"),
    })
}

/// Checks step `si` of `n` of sequence `tasks[ti]` against the objects and the steps before it.
fn checked_step(
    ctx: &Ctx<'_>,
    ti: usize,
    si: usize,
    n: usize,
    s: &Spanned<RawStep>,
    known: &Known<'_>,
    checked: &[CheckedStep],
) -> Result<CheckedStep, PipelineError> {
    let (sspan, s) = (s.span(), s.get_ref());
    let at = format!("tasks[{ti}].steps[{si}]");
    let o = s.object.get_ref();
    if !known.objects.contains_key(o) {
        let m = match known.object_families.get(o) {
            Some(members) => format!(
                "{at}.object: a step names one object; `{o}` is a family of {} (name a member, such as `{}`)",
                members.len(),
                members[0]
            ),
            None => format!(
                "{at}.object: no object named `{o}` (defined: {})",
                known.objects.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        };
        return Err(ctx.err(s.object.span(), m));
    }
    if checked.iter().any(|c| &c.object == o) {
        return Err(ctx.err(
            s.object.span(),
            format!("{at}.object: `{o}` is moved by an earlier step already (each step moves a different object)"),
        ));
    }
    let start = s.start.as_ref().map(|v| *v.get_ref()).unwrap_or(0.0);
    Ok(match s.kind {
        TaskKind::Open | TaskKind::Close => {
            if let Some(to) = &s.to {
                return Err(ctx.err(to.span(), format!("{at}.to: only `pick_place` steps have a target surface")));
            }
            let missing = |f: &str| ctx.err(sspan.clone(), format!("{at}: `{}` steps need `{f}`", s.kind.name()));
            let goal = s.goal.as_ref().ok_or_else(|| missing("goal"))?;
            for v in [Some(goal), s.start.as_ref()].into_iter().flatten() {
                if !v.get_ref().is_finite() {
                    return Err(ctx.err(v.span(), format!("{at}: expected a finite number")));
                }
            }
            CheckedStep {
                kind: s.kind,
                object: o.clone(),
                joint: s.joint.clone().ok_or_else(|| missing("joint"))?,
                handle: s.handle.clone().ok_or_else(|| missing("handle"))?,
                start,
                goal: *goal.get_ref(),
                to: None,
                place: ctx.place(&sspan),
            }
        }
        TaskKind::PickPlace => {
            let to = s.to.as_ref().ok_or_else(|| {
                ctx.err(
                    sspan.clone(),
                    format!("{at}: `pick_place` steps need `to` (the surface to place the object on)"),
                )
            })?;
            if s.joint.is_some() || s.goal.is_some() || s.start.is_some() {
                return Err(
                    ctx.err(sspan.clone(), format!("{at}: `pick_place` steps have no `joint`, `start` or `goal`"))
                );
            }
            check_name(ctx, "surface", to.get_ref(), to.span())?;
            if !known.objects[o].is_rigid() {
                return Err(ctx.err(s.object.span(), format!("{at}.object: `{o}` is not a rigid object (pick_place takes a generator box, can, bottle, mug or bowl, or a `mesh`)")));
            }
            // Where the object ends is drawn when its field is built, so no later step could
            // know where it stands.
            if si + 1 != n {
                return Err(ctx.err(sspan.clone(), format!("{at}: a `pick_place` step must be the sequence's last")));
            }
            CheckedStep {
                kind: s.kind,
                object: o.clone(),
                joint: String::new(),
                handle: s.handle.clone().unwrap_or_else(|| "body".into()),
                start: 0.0,
                goal: 0.0,
                to: Some(to.get_ref().clone()),
                place: ctx.place(&sspan),
            }
        }
        TaskKind::Sequence => {
            return Err(
                ctx.err(sspan, format!("{at}.kind: a step is `open`, `close` or `pick_place`, not a `sequence`"))
            );
        }
    })
}

/// Checks and expands a `sequence` task: one sequence per robot and per scene that may place
/// every step's object; step `k` becomes the task `<sequence id>/<k>-<kind>`.
#[allow(clippy::too_many_arguments)]
fn sequence(
    ctx: &Ctx<'_>,
    ti: usize,
    t: &RawTask,
    span: Range<usize>,
    known: &Known<'_>,
    tasks: &mut Vec<Task>,
    sequences: &mut Vec<Sequence>,
    ids: &mut HashSet<String>,
) -> Result<(), PipelineError> {
    let here = |m: String| ctx.err(span.clone(), m);
    if t.object.is_some()
        || t.joint.is_some()
        || t.handle.is_some()
        || t.start.is_some()
        || t.goal.is_some()
        || t.to.is_some()
    {
        return Err(here(format!(
            "tasks[{ti}]: a `sequence` names its objects, joints, goals and surfaces per step (`steps`), not at the top"
        )));
    }
    let steps = t.steps.as_ref().ok_or_else(|| {
        here(format!("tasks[{ti}]: `sequence` tasks need `steps` (an array of tables, one per step)"))
    })?;
    let n = steps.get_ref().len();
    if n < 2 {
        return Err(ctx.err(steps.span(), format!("tasks[{ti}].steps: a sequence has at least two steps, found {n}")));
    }
    let base = match &t.name {
        Some(name) => {
            check_name(ctx, "task", name.get_ref(), name.span())?;
            name.get_ref().clone()
        }
        None => "sequence".into(),
    };
    let mut checked: Vec<CheckedStep> = Vec::new();
    for (si, s) in steps.get_ref().iter().enumerate() {
        let step = checked_step(ctx, ti, si, n, s, known, &checked)?;
        checked.push(step);
    }
    for r in &t.robot.get_ref().0 {
        if !known.robots.contains_key(r) {
            return Err(ctx.err(
                t.robot.span(),
                format!(
                    "tasks[{ti}].robot: no robot named `{r}` (defined: {})",
                    known.robots.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ));
        }
    }
    let mut scenes = Vec::new();
    for s in &t.scene.get_ref().0 {
        match (known.scenes.contains_key(s), known.scene_families.get(s)) {
            (_, Some(members)) => scenes.extend(members.iter().cloned()),
            (true, None) => scenes.push(s.clone()),
            _ => {
                return Err(ctx.err(
                    t.scene.span(),
                    format!(
                        "tasks[{ti}].scene: no scene named `{s}` (defined: {})",
                        known.scenes.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
        }
    }
    let place = ctx.place(&span);
    let before = sequences.len();
    for r in &t.robot.get_ref().0 {
        for sc in scenes.iter().filter(|sc| checked.iter().all(|c| known.scenes[*sc].may_place(&c.object))) {
            let id = format!("{base}/{r}/{sc}");
            if !ids.insert(id.clone()) {
                return Err(here(format!("tasks[{ti}]: task `{id}` is already defined by an earlier entry")));
            }
            let first = tasks.len();
            for (si, c) in checked.iter().enumerate() {
                let world = checked
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != si)
                    .map(|(j, o)| ObjectState {
                        object: o.object.clone(),
                        joint: (!o.joint.is_empty()).then(|| o.joint.clone()),
                        state: if j < si { o.goal } else { o.start },
                    })
                    .collect();
                tasks.push(Task {
                    id: format!("{id}/{si}-{}", c.kind.name()),
                    kind: c.kind,
                    robot: r.clone(),
                    object: c.object.clone(),
                    scene: sc.clone(),
                    joint: c.joint.clone(),
                    handle: c.handle.clone(),
                    start: c.start,
                    goal: c.goal,
                    to: c.to.clone(),
                    place: c.place,
                    part_of: Some(id.clone()),
                    world,
                });
            }
            sequences.push(Sequence {
                id,
                robot: r.clone(),
                scene: sc.clone(),
                steps: (first..tasks.len()).collect(),
                place,
            });
        }
    }
    if sequences.len() == before {
        return Err(here(format!(
            "tasks[{ti}]: no scene of the sequence places every step's object (a generated scene places the objects in its `objects` table)"
        )));
    }
    Ok(())
}
