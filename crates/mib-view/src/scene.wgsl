// Shaders of mib-view: lit instanced meshes (bones, joint spheres) and the ground grid.
// Colours are linear; the render target is sRGB, so the hardware encodes on write.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    // xyz: direction towards the light.
    light: vec4<f32>,
    // x: floor height, y: grid spacing, z: half extent, w: unused.
    ground: vec4<f32>,
    // xy: grid centre (world XZ).
    ground_center: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;

struct MeshIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
};

struct InstanceIn {
    @location(2) translation: vec4<f32>,
    @location(3) scale: vec4<f32>,
    @location(4) rotation: vec4<f32>,
    @location(5) color: vec4<f32>,
};

struct MeshOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

fn rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

@vertex
fn vs_mesh(v: MeshIn, i: InstanceIn) -> MeshOut {
    var out: MeshOut;
    let world = i.translation.xyz + rotate(i.rotation, v.position * i.scale.xyz);
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.world = world;
    // Normals transform with the inverse scale (inverse transpose of R·S is R·S⁻¹).
    out.normal = rotate(i.rotation, v.normal / i.scale.xyz);
    out.color = i.color;
    return out;
}

@fragment
fn fs_mesh(o: MeshOut) -> @location(0) vec4<f32> {
    let n = normalize(o.normal);
    let l = normalize(g.light.xyz);
    let v = normalize(g.eye.xyz - o.world);
    let diffuse = max(dot(n, l), 0.0);
    let hemisphere = 0.5 + 0.5 * n.y;
    let h = normalize(l + v);
    let specular = pow(max(dot(n, h), 0.0), 40.0) * 0.2;
    let rim = pow(1.0 - max(dot(n, v), 0.0), 3.0) * 0.15;
    let rgb = o.color.rgb * (0.18 + 0.22 * hemisphere + 0.7 * diffuse) + vec3<f32>(specular + rim);
    return vec4<f32>(rgb, o.color.a);
}

struct GridOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
};

@vertex
fn vs_grid(@builtin(vertex_index) index: u32) -> GridOut {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let c = corners[index];
    let world = vec3<f32>(
        g.ground_center.x + c.x * g.ground.z,
        g.ground.x,
        g.ground_center.y + c.y * g.ground.z,
    );
    var out: GridOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.world = world;
    return out;
}

fn grid_line(p: vec2<f32>) -> f32 {
    let w = max(fwidth(p), vec2<f32>(1e-6));
    let d = abs(fract(p - 0.5) - 0.5) / w;
    return 1.0 - min(min(d.x, d.y), 1.0);
}

@fragment
fn fs_grid(o: GridOut) -> @location(0) vec4<f32> {
    let p = o.world.xz / g.ground.y;
    let minor = grid_line(p);
    let major = grid_line(p / 5.0);
    let r = distance(o.world.xz, g.ground_center.xy) / g.ground.z;
    let fade = 1.0 - smoothstep(0.55, 1.0, r);
    let floor_alpha = 0.35;
    let line = max(minor * 0.45, major);
    let rgb = mix(vec3<f32>(0.035), vec3<f32>(0.33), line);
    return vec4<f32>(rgb, (floor_alpha + 0.65 * line) * fade);
}
