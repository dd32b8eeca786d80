//! World poses of every link of an episode, per sample: one task's trajectory through its AKRs
//! (grasps may switch or be let go: [`trajectory_poses`]), or a sequence's, whose steps each
//! pose their own object ([`sequence_poses`]). Shared by the dataset, MCAP and the renderer.

use crate::model::akr::{GRASP_JOINT, OBJECT_PREFIX};
use crate::model::kinematics::Model;
use nalgebra::Isometry3;

/// World link poses of every sample of a trajectory whose grasp may change or be let go
/// (grasp switching): `grasps[k]` is the grasp in use at sample `k` (`None` while released).
/// Every AKR of one (robot, object, handle) has the same links and joints, differing only in
/// the [`GRASP_JOINT`]'s origin, so one model (`models`' first) poses them all with that origin
/// set per sample: the held grasp's while attached, and while released the one that keeps the
/// handle where the last held sample left it (the object stays put while the robot moves), or
/// before the first grasp where that grasp takes it.
pub(crate) fn trajectory_poses(
    models: &std::collections::BTreeMap<usize, Model>,
    grasps: &[Option<usize>],
    positions: &[Vec<f64>],
) -> Result<Vec<Vec<Isometry3<f64>>>, String> {
    let (_, m) = models.iter().next().ok_or("no AKR model")?;
    let gj = m.joint(GRASP_JOINT).map_err(|e| e.to_string())?;
    let (tcp, handle) = (m.joints[gj].parent, m.joints[gj].child);
    let mut origins = std::collections::BTreeMap::new();
    for (&g, mg) in models {
        origins.insert(g, mg.joints[mg.joint(GRASP_JOINT).map_err(|e| e.to_string())?].origin);
    }
    let mut out = Vec::with_capacity(positions.len());
    // Samples released before the first grasp (a pick's approach) see the handle where that
    // grasp takes it.
    let mut held_handle: Option<Isometry3<f64>> = None;
    if let Some(k) = grasps.iter().position(|g| g.is_some())
        && k > 0
        && let (Some(g), Some(x)) = (grasps[k], positions.get(k))
    {
        let mut mg = m.clone();
        mg.joints[gj].origin = *origins.get(&g).ok_or_else(|| format!("no AKR model for grasp {g}"))?;
        held_handle = Some(mg.fk(x).map_err(|e| e.to_string())?[handle]);
    }
    for (k, x) in positions.iter().enumerate() {
        let mut poses = vec![Isometry3::identity(); m.links.len()];
        // The robot's links first (they do not depend on the grasp), then the grasp, then the
        // object; joints are in topological order, so one pass with the grasp set late works.
        let g = grasps.get(k).copied().flatten();
        let fixed = match g {
            Some(g) => Some(*origins.get(&g).ok_or_else(|| format!("no AKR model for grasp {g}"))?),
            None => None,
        };
        for (ji, j) in m.joints.iter().enumerate() {
            let o = if ji == gj {
                match (fixed, held_handle) {
                    (Some(o), _) => o,
                    (None, Some(h)) => poses[tcp].inverse() * h,
                    (None, None) => return Err(format!("sample {k} is released before any grasp held the handle")),
                }
            } else {
                j.origin
            };
            poses[j.child] = poses[j.parent] * o * j.motion(m.joint_value(ji, x));
        }
        if g.is_some() {
            held_handle = Some(poses[handle]);
        }
        out.push(poses);
    }
    Ok(out)
}

/// The name in a sequence of an AKR's object link or joint `akr_name` (`object/<x>`) whose
/// object is `object`: `<object>/<x>`.
pub(crate) fn sequence_name(object: &str, akr_name: &str) -> String {
    format!("{object}/{}", akr_name.strip_prefix(OBJECT_PREFIX).unwrap_or(akr_name))
}

/// One link of a sequence's episode: its name (the robot's links as the AKRs name them, an
/// object's links `<object>/<link>`), the step whose AKR poses it and its index there.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct SequenceLink {
    pub(crate) name: String,
    pub(crate) step: usize,
    pub(crate) link: usize,
}

/// The links of a sequence's episodes: the robot's (as the first step's AKR names them, none
/// of them with a `/`), then each step's object links as `<object>/<link>`. `steps` as in
/// [`sequence_poses`].
pub(crate) fn sequence_links(
    steps: &[(&std::collections::BTreeMap<usize, Model>, &str)],
) -> Result<Vec<SequenceLink>, String> {
    let mut links = Vec::new();
    for (k, (models, object)) in steps.iter().enumerate() {
        let m = models.values().next().ok_or_else(|| format!("step {k} holds no grasp"))?;
        if k == 0 {
            for (i, l) in m.links.iter().enumerate().filter(|(_, l)| !l.name.starts_with(OBJECT_PREFIX)) {
                if l.name.contains('/') {
                    return Err(format!(
                        "robot link `{}` has a `/` in its name, which a sequence's object links use",
                        l.name
                    ));
                }
                links.push(SequenceLink { name: l.name.clone(), step: 0, link: i });
            }
        }
        links.extend(
            m.links.iter().enumerate().filter(|(_, l)| l.name.starts_with(OBJECT_PREFIX)).map(|(i, l)| SequenceLink {
                name: sequence_name(object, &l.name),
                step: k,
                link: i,
            }),
        );
    }
    Ok(links)
}

/// A sequence episode's links and, per sample, their world poses (in the links' order).
pub(crate) type SequencePoses = (Vec<SequenceLink>, Vec<Vec<Isometry3<f64>>>);

/// World poses of every link of a sequence's episode (crate::planning::sequence), per sample. `steps[k]`:
/// step `k`'s AKR models by grasp (those its samples hold) and its object's name; `step_of`,
/// `held`: per sample its step and that step's grasp; `positions[k]`: the samples as step `k`'s
/// AKR states. Each step's AKR poses its object over the whole episode ([`trajectory_poses`]:
/// standing before the step's first grasp, where its last left it after); the robot's links
/// come from the sample's own step.
pub(crate) fn sequence_poses(
    steps: &[(&std::collections::BTreeMap<usize, Model>, &str)],
    step_of: &[usize],
    held: &[Option<usize>],
    positions: &[Vec<Vec<f64>>],
) -> Result<SequencePoses, String> {
    let links = sequence_links(steps)?;
    let robot = links.iter().take_while(|l| l.step == 0 && !l.name.contains('/')).count();
    let mut posed = Vec::new();
    let mut robot_at: Vec<Vec<usize>> = Vec::new();
    for (k, (models, _)) in steps.iter().enumerate() {
        let m = models.values().next().ok_or_else(|| format!("step {k} holds no grasp"))?;
        // Where this step's model has each robot link.
        robot_at
            .push(links[..robot].iter().map(|l| m.link(&l.name).map_err(|e| e.to_string())).collect::<Result<_, _>>()?);
        let grasps: Vec<Option<usize>> =
            step_of.iter().zip(held).map(|(&s, &g)| if s == k { g } else { None }).collect();
        posed.push(trajectory_poses(models, &grasps, &positions[k])?);
    }
    let out = (0..step_of.len())
        .map(|s| {
            let k = step_of[s];
            links
                .iter()
                .enumerate()
                .map(|(i, l)| if i < robot { posed[k][s][robot_at[k][i]] } else { posed[l.step][s][l.link] })
                .collect()
        })
        .collect();
    Ok((links, out))
}
