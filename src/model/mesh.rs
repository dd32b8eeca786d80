//! Triangle meshes: loading (STL, OBJ, COLLADA through mesh-loader), URDF primitives as meshes,
//! merging, transforming, and writing OBJ (+ MTL) deterministically.
//!
//! Invariants:
//! - Coordinates are metres in the frame the mesh was placed in; `TriMesh` stores f64.
//! - Every triangle carries a material index into `materials` (diffuse RGBA); a mesh loaded
//!   without materials gets one default grey material.
//! - COLLADA `<up_axis>` is ignored (vertex data is taken as already in the link frame, as ROS
//!   tools do); URDF mesh `scale` is applied per axis on load.
//! - `write_obj` gives the same bytes for the same mesh (floats in shortest round-trip form).

use nalgebra::{Isometry3, Point3, Vector3};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Errors reading meshes.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    #[error("{}: cannot load mesh: {source}", path.display())]
    Load { path: PathBuf, source: std::io::Error },
    #[error("{}: unsupported mesh format (expected .stl, .obj or .dae)", path.display())]
    Format { path: PathBuf },
    #[error("{}: mesh has no triangles", path.display())]
    Empty { path: PathBuf },
    #[error("{}: {message}", path.display())]
    Malformed { path: PathBuf, message: String },
}

/// The most triangles a mesh file may hold (a scanned kitchen has a few million).
pub(crate) const MAX_TRIANGLES: u64 = 20_000_000;

/// A binary STL states its triangle count in its header: the file must hold exactly that many
/// 50-byte records (one that does not, and does not start as ASCII STL, is refused before a
/// loader trusts the count), and the count must be within [`MAX_TRIANGLES`].
fn check_stl_size(path: &Path) -> Result<(), MeshError> {
    use std::io::Read;
    let load = |e| MeshError::Load { path: path.to_path_buf(), source: e };
    let mut f = std::fs::File::open(path).map_err(load)?;
    let len = f.metadata().map_err(load)?.len();
    let mut head = [0u8; 84];
    let n = f.by_ref().take(84).read(&mut head).map_err(load)?;
    let ascii = head[..n.min(5)].eq_ignore_ascii_case(b"solid");
    if n < 84 {
        return if ascii {
            Ok(())
        } else {
            Err(MeshError::Malformed {
                path: path.to_path_buf(),
                message: format!("{len} bytes is too short for an STL file"),
            })
        };
    }
    let count = u64::from(u32::from_le_bytes([head[80], head[81], head[82], head[83]]));
    let expected = 84 + 50 * count;
    if expected == len {
        if count > MAX_TRIANGLES {
            return Err(MeshError::Malformed {
                path: path.to_path_buf(),
                message: format!("{count} triangles; at most {MAX_TRIANGLES} are supported"),
            });
        }
        return Ok(());
    }
    if ascii {
        if len > MAX_TRIANGLES * 50 {
            return Err(MeshError::Malformed {
                path: path.to_path_buf(),
                message: format!("an ASCII STL of {len} bytes; at most {} bytes are supported", MAX_TRIANGLES * 50),
            });
        }
        return Ok(());
    }
    Err(MeshError::Malformed {
        path: path.to_path_buf(),
        message: format!("binary STL header claims {count} triangles ({expected} bytes), the file has {len} bytes"),
    })
}

/// Diffuse colour, RGBA in [0, 1].
pub(crate) type Rgba = [f32; 4];

pub const DEFAULT_RGBA: Rgba = [0.7, 0.7, 0.7, 1.0];

#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
    /// Material index of each triangle.
    pub(crate) material: Vec<u32>,
    pub(crate) materials: Vec<Rgba>,
}

impl TriMesh {
    pub(crate) fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// Loads a mesh file, scaling each axis by `scale`.
    pub fn load(path: &Path, scale: Vector3<f64>) -> Result<TriMesh, MeshError> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if ext.as_deref() == Some("stl") {
            check_stl_size(path)?;
        }
        let loader = mesh_loader::Loader::default();
        let scene = match ext.as_deref() {
            Some("stl") => loader.load_stl(path),
            Some("obj") => loader.load_obj(path),
            Some("dae") => loader.load_collada(path),
            _ => return Err(MeshError::Format { path: path.to_path_buf() }),
        }
        .map_err(|e| MeshError::Load { path: path.to_path_buf(), source: e })?;
        let mut out = TriMesh::default();
        for (i, m) in scene.meshes.iter().enumerate() {
            let rgba = scene.materials.get(i).and_then(|mat| mat.color.diffuse).unwrap_or(DEFAULT_RGBA);
            let mi = out.material_index(rgba);
            let base = out.vertices.len() as u32;
            out.vertices.extend(
                m.vertices
                    .iter()
                    .map(|v| Point3::new(v[0] as f64 * scale.x, v[1] as f64 * scale.y, v[2] as f64 * scale.z)),
            );
            for f in &m.faces {
                out.triangles.push([base + f[0], base + f[1], base + f[2]]);
                out.material.push(mi);
            }
        }
        // A negative determinant scale mirrors the mesh: flip windings to keep normals outward.
        if scale.x * scale.y * scale.z < 0.0 {
            for t in &mut out.triangles {
                t.swap(1, 2);
            }
        }
        if out.is_empty() {
            return Err(MeshError::Empty { path: path.to_path_buf() });
        }
        Ok(out)
    }

    fn material_index(&mut self, rgba: Rgba) -> u32 {
        match self.materials.iter().position(|m| *m == rgba) {
            Some(i) => i as u32,
            None => {
                self.materials.push(rgba);
                (self.materials.len() - 1) as u32
            }
        }
    }

    /// An axis-aligned box centred at the origin.
    pub fn cuboid(size: Vector3<f64>, rgba: Rgba) -> TriMesh {
        let h = size / 2.0;
        let mut m = TriMesh { materials: vec![rgba], ..TriMesh::default() };
        for i in 0..8 {
            m.vertices.push(Point3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            ));
        }
        // Two outward-facing triangles per face.
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        for q in quads {
            m.triangles.push([q[0], q[1], q[2]]);
            m.triangles.push([q[0], q[2], q[3]]);
        }
        m.material = vec![0; m.triangles.len()];
        m
    }

    /// A cylinder along z, centred at the origin, with `segments` sides.
    pub(crate) fn cylinder(radius: f64, length: f64, segments: u32, rgba: Rgba) -> TriMesh {
        let n = segments.max(3);
        let mut m = TriMesh { materials: vec![rgba], ..TriMesh::default() };
        for z in [-length / 2.0, length / 2.0] {
            for i in 0..n {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                m.vertices.push(Point3::new(radius * a.cos(), radius * a.sin(), z));
            }
        }
        let bottom = m.vertices.len() as u32;
        m.vertices.push(Point3::new(0.0, 0.0, -length / 2.0));
        m.vertices.push(Point3::new(0.0, 0.0, length / 2.0));
        for i in 0..n {
            let j = (i + 1) % n;
            m.triangles.push([i, j, n + j]);
            m.triangles.push([i, n + j, n + i]);
            m.triangles.push([bottom, j, i]);
            m.triangles.push([bottom + 1, n + i, n + j]);
        }
        m.material = vec![0; m.triangles.len()];
        m
    }

    /// A UV sphere centred at the origin.
    pub fn sphere(radius: f64, segments: u32, rgba: Rgba) -> TriMesh {
        let (nu, nv) = (segments.max(3), (segments / 2).max(2));
        let mut m = TriMesh { materials: vec![rgba], ..TriMesh::default() };
        m.vertices.push(Point3::new(0.0, 0.0, -radius));
        for v in 1..nv {
            let phi = std::f64::consts::PI * v as f64 / nv as f64 - std::f64::consts::FRAC_PI_2;
            for u in 0..nu {
                let th = std::f64::consts::TAU * u as f64 / nu as f64;
                m.vertices.push(Point3::new(
                    radius * phi.cos() * th.cos(),
                    radius * phi.cos() * th.sin(),
                    radius * phi.sin(),
                ));
            }
        }
        m.vertices.push(Point3::new(0.0, 0.0, radius));
        let top = m.vertices.len() as u32 - 1;
        let ring = |v: u32, u: u32| 1 + (v - 1) * nu + (u % nu);
        for u in 0..nu {
            m.triangles.push([0, ring(1, u + 1), ring(1, u)]);
            m.triangles.push([top, ring(nv - 1, u), ring(nv - 1, u + 1)]);
        }
        for v in 1..nv - 1 {
            for u in 0..nu {
                m.triangles.push([ring(v, u), ring(v, u + 1), ring(v + 1, u + 1)]);
                m.triangles.push([ring(v, u), ring(v + 1, u + 1), ring(v + 1, u)]);
            }
        }
        m.material = vec![0; m.triangles.len()];
        m
    }

    /// Applies a rigid transform to every vertex.
    pub fn transform(&mut self, iso: &Isometry3<f64>) {
        for v in &mut self.vertices {
            *v = iso * *v;
        }
    }

    /// Scales every vertex uniformly about the origin.
    pub(crate) fn scale(&mut self, s: f64) {
        for v in &mut self.vertices {
            v.coords *= s;
        }
    }

    /// Appends `other`, merging identical materials.
    pub(crate) fn append(&mut self, other: &TriMesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        let remap: Vec<u32> = other.materials.iter().map(|&c| self.material_index(c)).collect();
        for (t, &mi) in other.triangles.iter().zip(&other.material) {
            self.triangles.push([base + t[0], base + t[1], base + t[2]]);
            self.material.push(remap[mi as usize]);
        }
    }

    /// Axis-aligned bounds (min, max); `None` when empty.
    /// A coarser copy by vertex clustering: vertices merge per cubic cell of `cell_m` metres
    /// (to their mean), triangles whose corners fall in fewer than three cells are dropped, as
    /// are repeats. Shapes keep their extent to within a cell; deterministic.
    pub fn clustered(&self, cell_m: f64) -> TriMesh {
        let mut cell_of: HashMap<[i64; 3], u32> = HashMap::new();
        let mut sums: Vec<(Vector3<f64>, u32)> = Vec::new();
        let remap: Vec<u32> = self
            .vertices
            .iter()
            .map(|v| {
                let key = [(v.x / cell_m).floor() as i64, (v.y / cell_m).floor() as i64, (v.z / cell_m).floor() as i64];
                let id = *cell_of.entry(key).or_insert_with(|| {
                    sums.push((Vector3::zeros(), 0));
                    sums.len() as u32 - 1
                });
                sums[id as usize].0 += v.coords;
                sums[id as usize].1 += 1;
                id
            })
            .collect();
        let mut out = TriMesh {
            vertices: sums.iter().map(|(s, n)| Point3::from(s / *n as f64)).collect(),
            materials: self.materials.clone(),
            ..TriMesh::default()
        };
        let mut seen = std::collections::HashSet::new();
        for (t, tri) in self.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| remap[i as usize]);
            if a == b || b == c || a == c {
                continue;
            }
            let mut k = [a, b, c];
            k.sort_unstable();
            if seen.insert(k) {
                out.triangles.push([a, b, c]);
                out.material.push(self.material.get(t).copied().unwrap_or(0));
            }
        }
        out
    }

    /// Binary STL (little-endian, 50 bytes per triangle, facet normals from the winding).
    pub(crate) fn to_stl(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(84 + 50 * self.triangles.len());
        let mut header = [0u8; 80];
        header[..8].copy_from_slice(b"automoma");
        out.extend_from_slice(&header);
        out.extend_from_slice(&(self.triangles.len() as u32).to_le_bytes());
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(&(c - a)).try_normalize(0.0).unwrap_or_default();
            for v in [n.x, n.y, n.z, a.x, a.y, a.z, b.x, b.y, b.z, c.x, c.y, c.z] {
                out.extend_from_slice(&(v as f32).to_le_bytes());
            }
            out.extend_from_slice(&[0, 0]);
        }
        out
    }

    pub fn bounds(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        let first = *self.vertices.first()?;
        Some(self.vertices.iter().fold((first, first), |(lo, hi), v| (lo.inf(v), hi.sup(v))))
    }

    /// Surface area, square metres.
    pub(crate) fn area(&self) -> f64 {
        self.triangles.iter().map(|t| self.triangle(t).2).sum()
    }

    fn triangle(&self, t: &[u32; 3]) -> (Point3<f64>, Vector3<f64>, f64) {
        let (a, b, c) = (self.vertices[t[0] as usize], self.vertices[t[1] as usize], self.vertices[t[2] as usize]);
        let n = (b - a).cross(&(c - a));
        (Point3::from((a.coords + b.coords + c.coords) / 3.0), n, n.norm() / 2.0)
    }

    /// The mesh split into connected pieces (triangles joined through shared vertex positions,
    /// compared to a micrometre), in order of first triangle. Real collision meshes are often
    /// several closed shells that overlap; each piece is then one solid.
    pub(crate) fn shells(&self) -> Vec<TriMesh> {
        let key = |p: &Point3<f64>| [p.x, p.y, p.z].map(|x| (x * 1e6).round() as i64);
        let mut id_of = std::collections::HashMap::new();
        let vid: Vec<usize> = self
            .vertices
            .iter()
            .map(|v| {
                let n = id_of.len();
                *id_of.entry(key(v)).or_insert(n)
            })
            .collect();
        let mut parent: Vec<usize> = (0..id_of.len()).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        for t in &self.triangles {
            let a = find(&mut parent, vid[t[0] as usize]);
            for &v in &t[1..] {
                let b = find(&mut parent, vid[v as usize]);
                if a != b {
                    parent[b] = a;
                }
            }
        }
        let mut order: Vec<usize> = Vec::new();
        let mut piece_of_root = std::collections::HashMap::new();
        let mut pieces: Vec<TriMesh> = Vec::new();
        for (ti, t) in self.triangles.iter().enumerate() {
            let root = find(&mut parent, vid[t[0] as usize]);
            let pi = *piece_of_root.entry(root).or_insert_with(|| {
                order.push(root);
                pieces.push(TriMesh { materials: self.materials.clone(), ..TriMesh::default() });
                pieces.len() - 1
            });
            let p = &mut pieces[pi];
            let base = p.vertices.len() as u32;
            for &v in t {
                p.vertices.push(self.vertices[v as usize]);
            }
            p.triangles.push([base, base + 1, base + 2]);
            p.material.push(self.material[ti]);
        }
        pieces
    }

    /// OBJ text (and the MTL text it references as `mtl_name`, if it has materials).
    pub(crate) fn write_obj(&self, mtl_name: &str) -> (String, String) {
        let mut obj = String::with_capacity(self.vertices.len() * 40 + self.triangles.len() * 20);
        let mut mtl = String::new();
        let _ = writeln!(
            obj,
            "# automoma mesh: {} vertices, {} triangles (metres)",
            self.vertices.len(),
            self.triangles.len()
        );
        let _ = writeln!(obj, "mtllib {mtl_name}");
        for v in &self.vertices {
            let _ = writeln!(obj, "v {} {} {}", v.x, v.y, v.z);
        }
        for (mi, c) in self.materials.iter().enumerate() {
            let _ = writeln!(mtl, "newmtl m{mi}\nKd {} {} {}\nd {}\n", c[0], c[1], c[2], c[3]);
            let _ = writeln!(obj, "usemtl m{mi}");
            for (t, _) in self.triangles.iter().zip(&self.material).filter(|(_, m)| **m as usize == mi) {
                let _ = writeln!(obj, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
            }
        }
        (obj, mtl)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets").join(rel)
    }

    #[test]
    fn real_meshes_of_every_format_load() {
        for f in [
            "franka_panda/meshes/collision/link1.stl",
            "franka_panda/meshes/visual/link1.dae",
            "objects/sektion_cabinet/meshes/door_right.obj",
        ] {
            let m = TriMesh::load(&shared(f), Vector3::repeat(1.0)).unwrap_or_else(|e| panic!("{e}"));
            let (lo, hi) = m.bounds().unwrap();
            let size = hi - lo;
            assert!(size.norm() > 0.05 && size.norm() < 2.0, "{f}: {size}");
        }
        let door =
            TriMesh::load(&shared("objects/sektion_cabinet/meshes/door_right.obj"), Vector3::repeat(1.0)).unwrap();
        assert!(door.materials.iter().any(|c| *c != DEFAULT_RGBA), "the MTL colour is read");
        assert!(matches!(TriMesh::load(Path::new("/x.ply"), Vector3::repeat(1.0)), Err(MeshError::Format { .. })));
    }

    #[test]
    fn a_binary_stl_must_hold_the_triangles_its_header_claims() {
        let dir = std::env::temp_dir().join(format!("automoma-stl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let one = TriMesh::cuboid(Vector3::repeat(0.1), DEFAULT_RGBA).to_stl();
        let ok = dir.join("ok.stl");
        std::fs::write(&ok, &one).unwrap();
        assert_eq!(TriMesh::load(&ok, Vector3::repeat(1.0)).unwrap().triangles.len(), 12);
        let mut lying = one.clone();
        lying[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
        let bad = dir.join("lying.stl");
        std::fs::write(&bad, &lying).unwrap();
        let e = TriMesh::load(&bad, Vector3::repeat(1.0)).unwrap_err().to_string();
        assert!(e.contains("header claims 4294967295 triangles") && e.contains("lying.stl"), "{e}");
        let text = dir.join("text.stl");
        std::fs::write(&text, b"not a mesh at all").unwrap();
        assert!(TriMesh::load(&text, Vector3::repeat(1.0)).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn primitives_have_the_right_size_and_area() {
        let b = TriMesh::cuboid(Vector3::new(1.0, 2.0, 3.0), DEFAULT_RGBA);
        assert!((b.area() - 22.0).abs() < 1e-12);
        let (lo, hi) = b.bounds().unwrap();
        assert_eq!(hi - lo, Vector3::new(1.0, 2.0, 3.0));
        let c = TriMesh::cylinder(0.5, 2.0, 256, DEFAULT_RGBA);
        let exact = 2.0 * std::f64::consts::PI * 0.5 * 2.0 + 2.0 * std::f64::consts::PI * 0.25;
        assert!((c.area() - exact).abs() / exact < 1e-3);
        let s = TriMesh::sphere(1.0, 128, DEFAULT_RGBA);
        assert!((s.area() - 4.0 * std::f64::consts::PI).abs() / (4.0 * std::f64::consts::PI) < 2e-3);
        // Outward normals: the signed volume is positive.
        for m in [&b, &c, &s] {
            let vol: f64 = m
                .triangles
                .iter()
                .map(|t| {
                    let (a, bb, cc) = (
                        m.vertices[t[0] as usize].coords,
                        m.vertices[t[1] as usize].coords,
                        m.vertices[t[2] as usize].coords,
                    );
                    a.dot(&bb.cross(&cc)) / 6.0
                })
                .sum();
            assert!(vol > 0.0);
        }
    }

    #[test]
    fn shells_separate_disjoint_pieces() {
        let mut m = TriMesh::cuboid(Vector3::repeat(1.0), DEFAULT_RGBA);
        let mut other = TriMesh::cuboid(Vector3::repeat(0.5), DEFAULT_RGBA);
        other.transform(&Isometry3::translation(0.3, 0.0, 0.0));
        m.append(&other);
        let shells = m.shells();
        assert_eq!(shells.len(), 2);
        assert_eq!(shells.iter().map(|s| s.triangles.len()).sum::<usize>(), 24);
        assert!((shells[0].area() - 6.0).abs() < 1e-9);
    }

    #[test]
    fn obj_output_is_deterministic_and_reloads() {
        let mut m = TriMesh::cuboid(Vector3::new(0.1, 0.2, 0.3), [1.0, 0.0, 0.0, 1.0]);
        m.append(&TriMesh::cylinder(0.05, 0.1, 12, DEFAULT_RGBA));
        let (obj, mtl) = m.write_obj("x.mtl");
        assert_eq!((obj.clone(), mtl.clone()), m.write_obj("x.mtl"));
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("x.obj"), &obj).unwrap();
        std::fs::write(d.path().join("x.mtl"), &mtl).unwrap();
        let back = TriMesh::load(&d.path().join("x.obj"), Vector3::repeat(1.0)).unwrap();
        assert_eq!(back.triangles.len(), m.triangles.len());
        assert!((back.area() - m.area()).abs() < 1e-6);
        assert_eq!(back.materials.len(), 2);
    }
}
