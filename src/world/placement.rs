//! Rigid objects placed on a scene's support surfaces (counter tops, tables, shelves): in their
//! preferred stable pose, at a seeded random (or a given) yaw, inset from the surface's edges and
//! clear of every obstacle box. Seeded: the same inputs give the same placements.

use crate::base::rng::Rng;
use crate::model::mesh::TriMesh;
use crate::world::rigid::{Rigid, StablePose, preferred_pose};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A horizontal support surface of a scene (a counter top, a table, a shelf): an axis-aligned
/// rectangle at height `centre[2]`, metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    pub(crate) name: String,
    pub centre: [f64; 3],
    pub size: [f64; 2],
}

/// Up to `n` placements of `rigid` on `surfaces`: a stable pose, a random yaw and a position
/// inset from the surface's edges, clear of every box in `obstacles` (axis-aligned
/// `(min, max)` corners). Seeded; the same inputs give the same placements.
pub fn placements(
    rigid: &Rigid,
    surfaces: &[Surface],
    obstacles: &[(Point3<f64>, Point3<f64>)],
    n: usize,
    seed: u64,
) -> Vec<(String, Isometry3<f64>)> {
    placements_of(&rigid.mesh, &rigid.stable, surfaces, obstacles, n, seed)
}

/// [`placements`] of a closed `mesh` with resting poses `stable` (as `stable.json` lists them).
pub(crate) fn placements_of(
    mesh: &TriMesh,
    stable: &[StablePose],
    surfaces: &[Surface],
    obstacles: &[(Point3<f64>, Point3<f64>)],
    n: usize,
    seed: u64,
) -> Vec<(String, Isometry3<f64>)> {
    placements_heading(mesh, stable, surfaces, obstacles, n, seed, None)
}

/// [`placements_of`], with every placement turned to `yaw` (radians about the world z axis,
/// applied after the stable pose) instead of a random one when given.
pub(crate) fn placements_heading(
    mesh: &TriMesh,
    stable: &[StablePose],
    surfaces: &[Surface],
    obstacles: &[(Point3<f64>, Point3<f64>)],
    n: usize,
    seed: u64,
    yaw: Option<f64>,
) -> Vec<(String, Isometry3<f64>)> {
    let mut rng = Rng::derive(seed, 0x91ace);
    let mut out = Vec::new();
    if stable.is_empty() || surfaces.is_empty() {
        return out;
    }
    for _ in 0..n * 50 {
        if out.len() == n {
            break;
        }
        let s = &surfaces[(rng.next_f64() * surfaces.len() as f64) as usize % surfaces.len()];
        let Some(sp) = preferred_pose(stable) else { break };
        // The draw happens either way, so a given heading moves no other draw.
        let drawn = rng.uniform(0.0, std::f64::consts::TAU);
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw.unwrap_or(drawn)) * sp.orientation();
        let mut m = mesh.clone();
        m.transform(&Isometry3::from_parts(Translation3::identity(), rot));
        let Some((lo, hi)) = m.bounds() else { continue };
        let (hx, hy) = ((hi.x - lo.x) / 2.0, (hi.y - lo.y) / 2.0);
        let (fx, fy) = (s.size[0] / 2.0 - hx - 0.02, s.size[1] / 2.0 - hy - 0.02);
        if fx < 0.0 || fy < 0.0 {
            continue;
        }
        let c =
            Vector3::new(s.centre[0] + rng.uniform(-fx, fx), s.centre[1] + rng.uniform(-fy, fy), s.centre[2] + 0.001);
        let pose = Isometry3::from_parts(
            Translation3::from(c + Vector3::new(-(lo.x + hi.x) / 2.0, -(lo.y + hi.y) / 2.0, -lo.z)),
            rot,
        );
        let (plo, phi) = (Point3::new(c.x - hx, c.y - hy, c.z), Point3::new(c.x + hx, c.y + hy, c.z + hi.z - lo.z));
        let clear = obstacles
            .iter()
            .all(|(a, b)| plo.x >= b.x || phi.x <= a.x || plo.y >= b.y || phi.y <= a.y || plo.z >= b.z || phi.z <= a.z);
        if clear {
            out.push((s.name.clone(), pose));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::rigid::{RigidFamily, RigidParams};

    #[test]
    fn a_can_rests_on_its_surface_and_the_same_seed_places_it_alike() {
        let r = Rigid::generate(
            "c",
            RigidFamily::Can,
            &RigidParams { radius_m: Some(0.033), height_m: Some(0.12), ..Default::default() },
            1,
        )
        .unwrap();
        let s = vec![Surface { name: "counter".into(), centre: [0.0, 0.0, 0.9], size: [1.0, 0.6] }];
        let ps = placements(&r, &s, &[], 5, 3);
        assert_eq!(ps.len(), 5);
        assert_eq!(ps, placements(&r, &s, &[], 5, 3));
        for (_, p) in &ps {
            let mut m = r.mesh.clone();
            m.transform(p);
            let (lo, _) = m.bounds().unwrap();
            assert!((lo.z - 0.901).abs() < 1e-6, "rests on the surface: {}", lo.z);
        }
    }
}
