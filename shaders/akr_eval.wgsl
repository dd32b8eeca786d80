// The planner's per-configuration evaluation on the GPU: one invocation per AKR configuration
// computes forward kinematics, sphere placement, the tip pose residual, sphere-vs-ESDF and floor
// clearances, sphere-pair gaps, and accumulates the cost, its gradient g = J^T r and the
// Gauss-Newton matrix H = J^T J. The same terms, culling rules and ESDF interpolation as the CPU
// backend (src/problem.rs, src/collision.rs, src/esdf.rs), in f32.
//
// Buffers are flat arrays; the layouts are written by src/gpu.rs (`Tables`). Units: metres,
// radians.
//
// Contacts add no loop iterations. A contact's Jacobian row is linear in w = (m_a, g, m_b),
// with g the clearance gradient, m_a = (p_a - o) x g and m_b = (p_b - o) x (-g) for its points
// p_a, p_b and a reference point o: joint j's entry is c_j . w, with c_j = (axis, s, 0) for a
// revolute joint above link a, (0, -s, axis) above link b, s = (anchor - o) x axis, and
// (0, +-axis, 0) for a prismatic one. So a link's (or a pair's) contacts are summed as
// W = sum w w^T and V = sum r w in straight-line code, and g = J^T r and H = J^T J come out once
// per link (or pair record) as c_j . V and c_i . W c_j over the joints above its links. This
// matters beyond speed: llvmpipe and lavapipe end every loop of an invocation once 65,535
// iterations have run in it all together (gallivm's loop limiter), silently; a dof x dof update
// per contact ran into that at a few hundred contacts and dropped the rest.

const MAX_LINKS: u32 = 64u;
const MAX_DOF: u32 = 16u;
// Invocations per (configuration, pair): each takes every PAIR_CHUNKS-th sphere of the first link.
const PAIR_CHUNKS: u32 = 4u;

struct Params {
    n_configs: u32,
    dof: u32,
    n_joints: u32,
    n_links: u32,
    n_pairs: u32,
    target_link: u32,
    // 0 fixed, 1 planar, 2 free
    constraint: u32,
    root: u32,
    dims: vec4<u32>,
    // origin x, y, z, voxel
    grid: vec4<f32>,
    target_t: vec4<f32>,
    target_r0: vec4<f32>,
    target_r1: vec4<f32>,
    target_r2: vec4<f32>,
    // tip_position, tip_rotation, collision, activation
    scales: vec4<f32>,
    // pair_activation
    scales2: vec4<f32>,
}

@group(0) @binding(0) var<uniform> P: Params;
// Per joint, 20 floats: origin rotation (9, row major), translation (3), axis (3), mimic
// multiplier, mimic offset, padding.
@group(0) @binding(1) var<storage, read> joint_f: array<f32>;
// Per joint, 4 words: parent link, child link, kind (0 fixed, 1 revolute, 2 prismatic), column
// (0xffffffff when the joint has no source).
@group(0) @binding(2) var<storage, read> joint_u: array<u32>;
// Per link, 8 floats: bound centre (3), bound radius, slack, padding.
@group(0) @binding(3) var<storage, read> link_f: array<f32>;
// Per link, 4 words: first sphere, sphere count, world flag (0 none, 1 field, 2 field and
// floor), offset of its movable-ancestor list in `above`.
@group(0) @binding(4) var<storage, read> link_u: array<u32>;
// Movable ancestors per link: count, then joint indices.
@group(0) @binding(5) var<storage, read> above: array<u32>;
// Spheres, 4 floats each: centre in the link frame (3), radius.
@group(0) @binding(6) var<storage, read> spheres: array<f32>;
@group(0) @binding(7) var<storage, read> pairs: array<u32>;
@group(0) @binding(8) var<storage, read> field: array<f32>;
@group(0) @binding(9) var<storage, read> q: array<f32>;
// Per configuration: cost, g (dof), H (dof x dof).
@group(0) @binding(10) var<storage, read_write> out: array<f32>;
// Per (configuration, pair): cost, g, H.
@group(0) @binding(11) var<storage, read_write> pair_out: array<f32>;
// Per configuration, what `main`'s FK found, for `pairs_main`: per link rotation (9, column
// major) and position (3), then per joint world axis (3) and anchor (3).
@group(0) @binding(12) var<storage, read_write> poses: array<f32>;

var<private> rot: array<mat3x3<f32>, MAX_LINKS>;
var<private> pos: array<vec3<f32>, MAX_LINKS>;
var<private> jaxis: array<vec3<f32>, MAX_LINKS>;
var<private> janchor: array<vec3<f32>, MAX_LINKS>;
var<private> row: array<f32, MAX_DOF>;
var<private> cost: f32;
// Start of this invocation's record in `out` (or `pair_out` when `to_pairs`); g and H
// accumulate there directly.
var<private> rec: u32;
var<private> to_pairs: bool;
// Contact sums (see the header): the blocks of W = sum w w^T, w = (m_a, g, m_b), and of
// V = sum r w, about the reference point `origin`.
var<private> w_aa: mat3x3<f32>;
var<private> w_ab: mat3x3<f32>;
var<private> w_ac: mat3x3<f32>;
var<private> w_bb: mat3x3<f32>;
var<private> w_bc: mat3x3<f32>;
var<private> w_cc: mat3x3<f32>;
var<private> v_a: vec3<f32>;
var<private> v_b: vec3<f32>;
var<private> v_c: vec3<f32>;
var<private> origin: vec3<f32>;
// The links whose joints the sums flush to: `flush_a`, and `flush_b` for a pair.
var<private> flush_a: u32;
var<private> flush_b: u32;
var<private> flush_pair: bool;

// Row-major 3x3 from 9 floats at `o` (WGSL matrices are column major: build from columns).
fn mat_at(o: u32) -> mat3x3<f32> {
    return mat3x3<f32>(
        vec3<f32>(joint_f[o], joint_f[o + 3u], joint_f[o + 6u]),
        vec3<f32>(joint_f[o + 1u], joint_f[o + 4u], joint_f[o + 7u]),
        vec3<f32>(joint_f[o + 2u], joint_f[o + 5u], joint_f[o + 8u]),
    );
}

fn axis_angle(a: vec3<f32>, t: f32) -> mat3x3<f32> {
    let c = cos(t);
    let s = sin(t);
    let k = 1.0 - c;
    // Columns of the Rodrigues matrix.
    return mat3x3<f32>(
        vec3<f32>(c + a.x * a.x * k, a.y * a.x * k + a.z * s, a.z * a.x * k - a.y * s),
        vec3<f32>(a.x * a.y * k - a.z * s, c + a.y * a.y * k, a.z * a.y * k + a.x * s),
        vec3<f32>(a.x * a.z * k + a.y * s, a.y * a.z * k - a.x * s, c + a.z * a.z * k),
    );
}

fn fk(base: u32) {
    rot[P.root] = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    pos[P.root] = vec3<f32>(0.0);
    for (var j = 0u; j < P.n_joints; j++) {
        let parent = joint_u[4u * j];
        let child = joint_u[4u * j + 1u];
        let kind = joint_u[4u * j + 2u];
        let col = joint_u[4u * j + 3u];
        let o = 20u * j;
        let r0 = rot[parent] * mat_at(o);
        let t0 = rot[parent] * vec3<f32>(joint_f[o + 9u], joint_f[o + 10u], joint_f[o + 11u]) + pos[parent];
        let axis = vec3<f32>(joint_f[o + 12u], joint_f[o + 13u], joint_f[o + 14u]);
        var v = 0.0;
        if (col != 0xffffffffu) {
            v = joint_f[o + 15u] * q[base + col] + joint_f[o + 16u];
        }
        jaxis[j] = r0 * axis;
        janchor[j] = t0;
        if (kind == 1u) {
            rot[child] = r0 * axis_angle(axis, v);
            pos[child] = t0;
        } else if (kind == 2u) {
            rot[child] = r0;
            pos[child] = t0 + r0 * (axis * v);
        } else {
            rot[child] = r0;
            pos[child] = t0;
        }
    }
}

fn pose_base(c: u32) -> u32 {
    return c * (12u * P.n_links + 6u * P.n_joints);
}

fn store_poses(c: u32) {
    let o = pose_base(c);
    for (var l = 0u; l < P.n_links; l++) {
        for (var k = 0u; k < 3u; k++) {
            poses[o + 12u * l + 3u * k] = rot[l][k].x;
            poses[o + 12u * l + 3u * k + 1u] = rot[l][k].y;
            poses[o + 12u * l + 3u * k + 2u] = rot[l][k].z;
        }
        poses[o + 12u * l + 9u] = pos[l].x;
        poses[o + 12u * l + 10u] = pos[l].y;
        poses[o + 12u * l + 11u] = pos[l].z;
    }
    let oj = o + 12u * P.n_links;
    for (var j = 0u; j < P.n_joints; j++) {
        poses[oj + 6u * j] = jaxis[j].x;
        poses[oj + 6u * j + 1u] = jaxis[j].y;
        poses[oj + 6u * j + 2u] = jaxis[j].z;
        poses[oj + 6u * j + 3u] = janchor[j].x;
        poses[oj + 6u * j + 4u] = janchor[j].y;
        poses[oj + 6u * j + 5u] = janchor[j].z;
    }
}

fn load_link(c: u32, l: u32) {
    let o = pose_base(c) + 12u * l;
    rot[l] = mat3x3<f32>(
        vec3<f32>(poses[o], poses[o + 1u], poses[o + 2u]),
        vec3<f32>(poses[o + 3u], poses[o + 4u], poses[o + 5u]),
        vec3<f32>(poses[o + 6u], poses[o + 7u], poses[o + 8u]),
    );
    pos[l] = vec3<f32>(poses[o + 9u], poses[o + 10u], poses[o + 11u]);
}

// The world axes and anchors of the movable joints above link l.
fn load_joints_above(c: u32, l: u32) {
    let oj = pose_base(c) + 12u * P.n_links;
    let o = link_u[4u * l + 3u];
    let n = above[o];
    for (var k = 0u; k < n; k++) {
        let j = above[o + 1u + k];
        jaxis[j] = vec3<f32>(poses[oj + 6u * j], poses[oj + 6u * j + 1u], poses[oj + 6u * j + 2u]);
        janchor[j] = vec3<f32>(poses[oj + 6u * j + 3u], poses[oj + 6u * j + 4u], poses[oj + 6u * j + 5u]);
    }
}

fn clear_row() {
    for (var d = 0u; d < MAX_DOF; d++) {
        row[d] = 0.0;
    }
}

// row += d(g . p)/dx for world point p fixed on link l, times f.
fn point_row(l: u32, p: vec3<f32>, g: vec3<f32>, f: f32) {
    let o = link_u[4u * l + 3u];
    let n = above[o];
    for (var k = 0u; k < n; k++) {
        let j = above[o + 1u + k];
        let col = joint_u[4u * j + 3u];
        let kind = joint_u[4u * j + 2u];
        var v = jaxis[j];
        if (kind == 1u) {
            v = cross(jaxis[j], p - janchor[j]);
        }
        row[col] += f * joint_f[20u * j + 15u] * dot(g, v);
    }
}

fn angular_row(l: u32, g: vec3<f32>, f: f32) {
    let o = link_u[4u * l + 3u];
    let n = above[o];
    for (var k = 0u; k < n; k++) {
        let j = above[o + 1u + k];
        if (joint_u[4u * j + 2u] == 1u) {
            row[joint_u[4u * j + 3u]] += f * joint_f[20u * j + 15u] * dot(g, jaxis[j]);
        }
    }
}

fn add(r: f32) {
    cost += r * r;
    for (var a = 0u; a < P.dof; a++) {
        let ja = row[a];
        out[rec + 1u + a] += ja * r;
        let hrow = rec + 1u + P.dof + a * P.dof;
        for (var b = 0u; b < P.dof; b++) {
            out[hrow + b] += ja * row[b];
        }
    }
}

fn outer(u: vec3<f32>, v: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(u * v.x, u * v.y, u * v.z);
}

fn clear_sums(o: vec3<f32>) {
    let z = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    w_aa = z;
    w_ab = z;
    w_ac = z;
    w_bb = z;
    w_bc = z;
    w_cc = z;
    v_a = vec3<f32>(0.0);
    v_b = vec3<f32>(0.0);
    v_c = vec3<f32>(0.0);
    origin = o;
}

// One contact with clearance gradient g at p_a (on link a) and, for a pair, p_b (on link b);
// r is its scaled residual.
fn sum_contact(pa: vec3<f32>, g: vec3<f32>, pb: vec3<f32>, pair: bool, r: f32) {
    let ma = cross(pa - origin, g);
    var mb = vec3<f32>(0.0);
    if (pair) {
        mb = cross(pb - origin, -g);
    }
    w_aa += outer(ma, ma);
    w_ab += outer(ma, g);
    w_ac += outer(ma, mb);
    w_bb += outer(g, g);
    w_bc += outer(g, mb);
    w_cc += outer(mb, mb);
    v_a += r * ma;
    v_b += r * g;
    v_c += r * mb;
    cost += r * r;
}

struct Coef {
    col: u32,
    a: vec3<f32>,
    b: vec3<f32>,
    c: vec3<f32>,
}

// The coefficients c of entry i of the joints above `flush_a`, then above `flush_b`.
fn coef(i: u32) -> Coef {
    var l = flush_a;
    var k = i;
    var side_b = false;
    let na = above[link_u[4u * flush_a + 3u]];
    if (i >= na) {
        l = flush_b;
        k = i - na;
        side_b = true;
    }
    let j = above[link_u[4u * l + 3u] + 1u + k];
    let m = joint_f[20u * j + 15u];
    let axis = jaxis[j];
    var res: Coef;
    res.col = joint_u[4u * j + 3u];
    res.a = vec3<f32>(0.0);
    res.b = vec3<f32>(0.0);
    res.c = vec3<f32>(0.0);
    var s = axis;
    if (joint_u[4u * j + 2u] == 1u) {
        s = cross(janchor[j] - origin, axis);
        if (side_b) {
            res.c = m * axis;
        } else {
            res.a = m * axis;
        }
    }
    if (side_b) {
        res.b = -m * s;
    } else {
        res.b = m * s;
    }
    return res;
}

fn rec_add(i: u32, v: f32) {
    if (to_pairs) {
        pair_out[i] += v;
    } else {
        out[i] += v;
    }
}

// g += J^T r and H += J^T J of the summed contacts, whose rows were -f c . w.
fn flush(f: f32) {
    var n = above[link_u[4u * flush_a + 3u]];
    if (flush_pair) {
        n += above[link_u[4u * flush_b + 3u]];
    }
    for (var e = 0u; e < n; e++) {
        let ce = coef(e);
        let ta = w_aa * ce.a + w_ab * ce.b + w_ac * ce.c;
        let tb = ce.a * w_ab + w_bb * ce.b + w_bc * ce.c;
        let tc = ce.a * w_ac + ce.b * w_bc + w_cc * ce.c;
        rec_add(rec + 1u + ce.col, -f * (dot(ce.a, v_a) + dot(ce.b, v_b) + dot(ce.c, v_c)));
        let hrow = rec + 1u + P.dof + ce.col * P.dof;
        for (var h = 0u; h < n; h++) {
            let cf = coef(h);
            rec_add(hrow + cf.col, f * f * (dot(cf.a, ta) + dot(cf.b, tb) + dot(cf.c, tc)));
        }
    }
}

fn cell(i: u32, j: u32, k: u32) -> f32 {
    return field[(k * P.dims.y + j) * P.dims.x + i];
}

// Signed distance and gradient at p: trilinear between voxel centres, clamped (as Esdf::sample).
fn sample(p: vec3<f32>) -> vec4<f32> {
    var b: vec3<u32>;
    var fr: vec3<f32>;
    for (var a = 0u; a < 3u; a++) {
        let dim = P.dims[a];
        let u = clamp((p[a] - P.grid[a]) / P.grid.w - 0.5, 0.0, f32(dim - 1u));
        let i = min(u32(u), max(dim, 2u) - 2u);
        b[a] = i;
        if (dim > 1u) {
            fr[a] = u - f32(i);
        } else {
            fr[a] = 0.0;
        }
    }
    let i1 = min(b.x + 1u, P.dims.x - 1u);
    let j1 = min(b.y + 1u, P.dims.y - 1u);
    let k1 = min(b.z + 1u, P.dims.z - 1u);
    let c000 = cell(b.x, b.y, b.z);
    let c001 = cell(b.x, b.y, k1);
    let c010 = cell(b.x, j1, b.z);
    let c011 = cell(b.x, j1, k1);
    let c100 = cell(i1, b.y, b.z);
    let c101 = cell(i1, b.y, k1);
    let c110 = cell(i1, j1, b.z);
    let c111 = cell(i1, j1, k1);
    let fx = fr.x;
    let fy = fr.y;
    let fz = fr.z;
    let cx00 = mix(c000, c100, fx);
    let cx10 = mix(c010, c110, fx);
    let cx01 = mix(c001, c101, fx);
    let cx11 = mix(c011, c111, fx);
    let v = mix(mix(cx00, cx10, fy), mix(cx01, cx11, fy), fz);
    let dx = mix(mix(c100 - c000, c110 - c010, fy), mix(c101 - c001, c111 - c011, fy), fz);
    let dy = mix(cx10 - cx00, cx11 - cx01, fz);
    let dz = mix(cx01, cx11, fy) - mix(cx00, cx10, fy);
    return vec4<f32>(v, vec3<f32>(dx, dy, dz) / P.grid.w);
}

fn sphere_centre(l: u32, s: u32) -> vec3<f32> {
    return rot[l] * vec3<f32>(spheres[4u * s], spheres[4u * s + 1u], spheres[4u * s + 2u]) + pos[l];
}

fn bound_centre(l: u32) -> vec3<f32> {
    return rot[l] * vec3<f32>(link_f[8u * l], link_f[8u * l + 1u], link_f[8u * l + 2u]) + pos[l];
}

// Rotation vector of a rotation matrix (as nalgebra's scaled_axis of the quaternion).
fn log_rot(r: mat3x3<f32>) -> vec3<f32> {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let c = clamp((tr - 1.0) * 0.5, -1.0, 1.0);
    let w = vec3<f32>(r[1][2] - r[2][1], r[2][0] - r[0][2], r[0][1] - r[1][0]);
    let s = length(w) * 0.5;
    let angle = atan2(s, c);
    if (s < 1e-7) {
        return w * 0.5;
    }
    return w * (0.5 * angle / s);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c >= P.n_configs) {
        return;
    }
    let dof = P.dof;
    let base = c * dof;
    fk(base);
    store_poses(c);
    cost = 0.0;
    let stride = 1u + dof + dof * dof;
    rec = c * stride;
    to_pairs = false;
    for (var a = 0u; a < stride; a++) {
        out[rec + a] = 0.0;
    }
    let s_tp = P.scales.x;
    let s_tr = P.scales.y;
    let s_c = P.scales.z;
    let act = P.scales.w;
    let pact = P.scales2.x;

    // Tip (target) pose residual.
    let tl = P.target_link;
    let dp = pos[tl] - P.target_t.xyz;
    // R_ref as columns from its rows.
    let rref = mat3x3<f32>(
        vec3<f32>(P.target_r0.x, P.target_r1.x, P.target_r2.x),
        vec3<f32>(P.target_r0.y, P.target_r1.y, P.target_r2.y),
        vec3<f32>(P.target_r0.z, P.target_r1.z, P.target_r2.z),
    );
    let dr = log_rot(rot[tl] * transpose(rref));
    var first = 0u;
    var last = 6u;
    if (P.constraint == 1u) {
        first = 2u;
        last = 5u;
    } else if (P.constraint == 2u) {
        last = 0u;
    }
    for (var comp = first; comp < last; comp++) {
        clear_row();
        var e = vec3<f32>(0.0);
        e[comp % 3u] = 1.0;
        if (comp < 3u) {
            point_row(tl, pos[tl], e, s_tp);
            add(dp[comp] * s_tp);
        } else {
            angular_row(tl, e, s_tr);
            add(dr[comp - 3u] * s_tr);
        }
    }

    if (s_c > 0.0) {
        // World: field and floor, per link with bound culling.
        for (var l = 0u; l < P.n_links; l++) {
            let flag = link_u[4u * l + 2u];
            let br = link_f[8u * l + 3u];
            let slack = link_f[8u * l + 4u];
            let bc = bound_centre(l);
            let bd = sample(bc).x + slack;
            let check_field = flag != 0u && bd - br <= act;
            let check_floor = flag == 2u && bc.z - br <= act;
            let s0 = link_u[4u * l];
            var ns = link_u[4u * l + 1u];
            if (!check_field && !check_floor) {
                ns = 0u;
            }
            clear_sums(bc);
            var touched = false;
            for (var s = s0; s < s0 + ns; s++) {
                let ctr = sphere_centre(l, s);
                let r = spheres[4u * s + 3u];
                if (check_field) {
                    let f = sample(ctr);
                    let clearance = f.x + slack - r;
                    if (clearance < act) {
                        sum_contact(ctr, f.yzw, ctr, false, (act - clearance) * s_c);
                        touched = true;
                    }
                }
                if (check_floor && ctr.z - r < act) {
                    sum_contact(ctr, vec3<f32>(0.0, 0.0, 1.0), ctr, false, (act - (ctr.z - r)) * s_c);
                    touched = true;
                }
            }
            if (touched) {
                flush_a = l;
                flush_pair = false;
                flush(s_c);
            }
        }
    }

    out[rec] = cost;
}

// One invocation per (configuration, sphere pair of links, chunk): the pair's contacts, into its
// own record of `pair_out` (`reduce_main` adds the records of a configuration up). It reads the
// two links' poses (and, at a contact, the joints above them) from `poses`, which `main` wrote
// in an earlier dispatch, instead of running FK again.
@compute @workgroup_size(64)
fn pairs_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let id = gid.x;
    if (id >= P.n_configs * P.n_pairs * PAIR_CHUNKS) {
        return;
    }
    let c = id / (P.n_pairs * PAIR_CHUNKS);
    let k = (id / PAIR_CHUNKS) % P.n_pairs;
    let chunk = id % PAIR_CHUNKS;
    let dof = P.dof;
    cost = 0.0;
    let stride = 1u + dof + dof * dof;
    rec = id * stride;
    // Without a contact only the record's cost slot is written (-1: nothing to add), which
    // keeps memory traffic to the pairs that touch.
    var touched = false;
    let s_c = P.scales.z;
    let pact = P.scales2.x;
    let la = pairs[2u * k];
    let lb = pairs[2u * k + 1u];
    if (s_c > 0.0) {
        load_link(c, la);
        load_link(c, lb);
        let ba = bound_centre(la);
        let bb = bound_centre(lb);
        let ra = link_f[8u * la + 3u];
        let rb = link_f[8u * lb + 3u];
        let sa0 = link_u[4u * la];
        var na = link_u[4u * la + 1u];
        if (length(ba - bb) - ra - rb > pact) {
            na = 0u;
        }
        let sb0 = link_u[4u * lb];
        let nb = link_u[4u * lb + 1u];
        clear_sums(ba);
        for (var s = sa0 + chunk; s < sa0 + na; s += PAIR_CHUNKS) {
            let ca = sphere_centre(la, s);
            let rsa = spheres[4u * s + 3u];
            var nt = nb;
            if (length(ca - bb) - rsa - rb > pact) {
                nt = 0u;
            }
            for (var t = sb0; t < sb0 + nt; t++) {
                let cb = sphere_centre(lb, t);
                let d = ca - cb;
                let dist = length(d);
                let gap = dist - rsa - spheres[4u * t + 3u];
                if (gap < pact) {
                    var g = vec3<f32>(0.0, 0.0, 1.0);
                    if (dist > 1e-12) {
                        g = d / dist;
                    }
                    sum_contact(ca, g, cb, true, (pact - gap) * s_c);
                    touched = true;
                }
            }
        }
    }
    if (touched) {
        for (var a = 0u; a < stride; a++) {
            pair_out[rec + a] = 0.0;
        }
        load_joints_above(c, la);
        load_joints_above(c, lb);
        to_pairs = true;
        flush_a = la;
        flush_b = lb;
        flush_pair = true;
        flush(s_c);
        pair_out[rec] = cost;
    } else {
        pair_out[rec] = -1.0;
    }
}

// One invocation per (configuration, record element): adds the configuration's pair records
// into its record of `out`, so the host reads back one record per configuration.
@compute @workgroup_size(64)
fn reduce_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let stride = 1u + P.dof + P.dof * P.dof;
    let id = gid.x;
    if (id >= P.n_configs * stride) {
        return;
    }
    let c = id / stride;
    let e = id % stride;
    let np = P.n_pairs * PAIR_CHUNKS;
    var s = out[id];
    for (var k = 0u; k < np; k++) {
        let r = (c * np + k) * stride;
        if (pair_out[r] >= 0.0) {
            s += pair_out[r + e];
        }
    }
    out[id] = s;
}
