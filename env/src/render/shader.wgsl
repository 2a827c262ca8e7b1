// The one render pipeline of odip-env: RGB (lit, sRGB target), and the camera
// z (bits of an f32) with the instance id in one Rg32Uint target, in one pass.
//
// Conventions: world positions in metres; `clip_from_world` maps OpenCV camera
// coordinates (x right, y down, z forward) to wgpu clip space with reverse z
// (near -> 1, far -> 0), so clip.w is the camera-frame z.

struct Globals {
    clip_from_world: mat4x4<f32>,
    eye: vec4<f32>,          // camera centre, world
    light_dir: vec4<f32>,    // unit, world, towards the light
    light_color: vec4<f32>,  // linear RGB
    ambient: vec4<f32>,      // linear RGB
};

@group(0) @binding(0) var<uniform> g: Globals;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec3<f32>,
    @location(3) pattern: u32,
    // Per instance.
    @location(4) m0: vec4<f32>,
    @location(5) m1: vec4<f32>,
    @location(6) m2: vec4<f32>,
    @location(7) m3: vec4<f32>,
    @location(8) n0: vec3<f32>,
    @location(9) n1: vec3<f32>,
    @location(10) n2: vec3<f32>,
    @location(11) tint: vec3<f32>,
    @location(12) id: u32,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    // Few varyings: triangle setup in a software rasteriser scales with them.
    @location(0) to_eye: vec3<f32>,
    @location(1) world_normal: vec3<f32>,
    @location(2) local_pos: vec3<f32>,
    @location(3) albedo: vec3<f32>,
    // pattern | (dominant local normal axis << 8), from the provoking vertex.
    @location(4) @interpolate(flat) pattern: u32,
    @location(5) @interpolate(flat) id: u32,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    let model = mat4x4<f32>(v.m0, v.m1, v.m2, v.m3);
    let normal_m = mat3x3<f32>(v.n0, v.n1, v.n2);
    let world = model * vec4<f32>(v.position, 1.0);
    var o: VertexOut;
    o.clip = g.clip_from_world * world;
    o.to_eye = g.eye.xyz - world.xyz;
    o.world_normal = normal_m * v.normal;
    o.local_pos = v.position;
    o.albedo = v.color * v.tint;
    let a = abs(v.normal);
    let axis = select(select(2u, 1u, a.y >= a.z), 0u, a.x >= a.y && a.x >= a.z);
    o.pattern = v.pattern | (axis << 8u);
    o.id = v.id;
    return o;
}

struct FragmentOut {
    @location(0) color: vec4<f32>,
    // (bits of the camera-frame z, instance id)
    @location(1) depth_id: vec2<u32>,
};

// PCG-style integer hash of a lattice cell, in [0, 1).
fn hash3(c: vec3<i32>) -> f32 {
    var h = bitcast<vec3<u32>>(c) * vec3<u32>(1664525u, 1013904223u, 2654435769u);
    var x = h.x ^ (h.y * 747796405u) ^ (h.z * 2891336453u);
    x = x ^ (x >> 16u);
    x = x * 2246822519u;
    x = x ^ (x >> 13u);
    x = x * 3266489917u;
    x = x ^ (x >> 16u);
    return f32(x >> 8u) * (1.0 / 16777216.0);
}

// Trilinear value noise in [0, 1).
fn value_noise(p: vec3<f32>) -> f32 {
    let i = vec3<i32>(floor(p));
    let f = fract(p);
    let s = f * f * (3.0 - 2.0 * f);
    let a = mix(hash3(i), hash3(i + vec3<i32>(1, 0, 0)), s.x);
    let b = mix(hash3(i + vec3<i32>(0, 1, 0)), hash3(i + vec3<i32>(1, 1, 0)), s.x);
    let c = mix(hash3(i + vec3<i32>(0, 0, 1)), hash3(i + vec3<i32>(1, 0, 1)), s.x);
    let d = mix(hash3(i + vec3<i32>(0, 1, 1)), hash3(i + vec3<i32>(1, 1, 1)), s.x);
    return mix(mix(a, b, s.y), mix(c, d, s.y), s.z);
}

// Brightness factor of the procedural pattern at a local position.
fn pattern_factor(code: u32, p: vec3<f32>) -> f32 {
    switch code & 255u {
        case 1u: {
            // Checker of 2 cm squares on the plane across the dominant normal axis
            // (a face that lies on a cell boundary would otherwise flicker).
            let axis = code >> 8u;
            var q: vec2<f32>;
            if axis == 0u {
                q = p.yz;
            } else if axis == 1u {
                q = p.xz;
            } else {
                q = p.xy;
            }
            let c = vec2<i32>(floor(q / 0.02));
            return select(0.75, 1.0, ((c.x + c.y) & 1) == 0);
        }
        case 2u: {
            // Wood: rings around the local x axis, warped by low-frequency noise.
            let r = length(p.yz) + 0.004 * value_noise(p * vec3<f32>(8.0, 60.0, 60.0));
            return 1.0 + 0.15 * sin(r * 785.0);
        }
        case 3u: {
            // Speckle: independent ±10 % per 2 mm cell.
            return 0.9 + 0.2 * hash3(vec3<i32>(floor(p * 500.0)));
        }
        case 4u: {
            // Stripes: bands 1 cm apart across the local z axis.
            return select(0.6, 1.0, fract(p.z * 50.0) < 0.5);
        }
        case 5u: {
            // Dots: 4 mm discs on a 1.5 cm lattice.
            let q = fract(p * 66.6667) - vec3<f32>(0.5);
            return select(1.0, 0.45, length(q) < 0.27);
        }
        case 6u: {
            // Blotches: value noise at 3 cm, between 0.55 and 1.15.
            return 0.55 + 0.6 * value_noise(p * 33.0);
        }
        default: {
            return 1.0;
        }
    }
}

@fragment
fn fs_main(i: VertexOut) -> FragmentOut {
    let albedo = i.albedo * pattern_factor(i.pattern, i.local_pos);
    let n = normalize(i.world_normal);
    let l = g.light_dir.xyz;
    let v = normalize(i.to_eye);
    let diffuse = max(dot(n, l), 0.0);
    let h = normalize(l + v);
    let spec = select(0.0, 0.12 * pow(max(dot(n, h), 0.0), 48.0), diffuse > 0.0);
    let lit = albedo * (g.ambient.xyz + g.light_color.xyz * diffuse) + g.light_color.xyz * spec;
    var o: FragmentOut;
    // The colour target is Rgba8UnormSrgb: the hardware encodes linear -> sRGB.
    o.color = vec4<f32>(clamp(lit, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
    // clip.w is the camera z; the fragment position carries 1 / w.
    o.depth_id = vec2<u32>(bitcast<u32>(1.0 / i.clip.w), i.id);
    return o;
}
