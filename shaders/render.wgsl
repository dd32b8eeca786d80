// Offscreen rendering of posed, indexed triangle meshes: colour (Lambert under a headlight), metric depth
// (the camera-frame z of the surface, metres) and segmentation (an id per part).
//
// Camera convention: OpenCV optical frame (x right, y down, z forward). `proj` maps
// camera-frame points to wgpu clip space from pinhole intrinsics; `view` is world -> camera.
// Each vertex names the frame (robot link, object link or the world) it rides on; `frames`
// holds those frames' world poses for the image being drawn.

struct Camera {
    view: mat4x4<f32>,
    proj: mat4x4<f32>,
};

@group(0) @binding(0) var<uniform> cam: Camera;
@group(0) @binding(1) var<storage, read> frames: array<mat4x4<f32>>;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) colour: vec4<f32>,
    // x: frame index, y: segmentation id.
    @location(2) ids: vec2<u32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec4<f32>,
    @location(1) p_cam: vec3<f32>,
    @location(2) @interpolate(flat) segment: u32,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    let world = frames[v.ids.x] * vec4<f32>(v.position, 1.0);
    let p = cam.view * world;
    var out: VertexOut;
    out.clip = cam.proj * p;
    out.colour = v.colour;
    out.p_cam = p.xyz;
    out.segment = v.ids.y;
    return out;
}

struct FragmentOut {
    @location(0) colour: vec4<f32>,
    // The f32 depth's bits: GL and GLES cannot draw into R32Float, every backend into R32Uint.
    @location(1) depth: u32,
    @location(2) segment: u32,
};

@fragment
fn fs_main(f: VertexOut) -> FragmentOut {
    // Flat normal from the surface's screen-space derivatives; headlight along the viewing axis,
    // both faces lit (meshes' windings vary).
    let n = normalize(cross(dpdx(f.p_cam), dpdy(f.p_cam)));
    let lambert = abs(n.z);
    var out: FragmentOut;
    out.colour = vec4<f32>(f.colour.rgb * (0.35 + 0.65 * lambert), 1.0);
    out.depth = bitcast<u32>(f.p_cam.z);
    out.segment = f.segment;
    return out;
}
