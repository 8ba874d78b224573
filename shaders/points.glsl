// The point pass: every resident node in one glMultiDrawArraysIndirect, per-node data indexed by
// gl_DrawIDARB. Positions are float32 relative to the node; the node-to-eye translation was formed
// in float64 on the CPU, so only small numbers reach the GPU (no jitter at UTM scale).
//
// Defines: COLOR_SCHEME (0 rgb, 1 classification, 2 intensity, 3 elevation, 4 return_number,
// 5 level), COLOR_TABLES (constant arrays from colors.py), EXPECT_LAYOUT (layout code the scheme
// reads), ADAPTIVE_SIZE, ROUND_POINTS, PARABOLOIDS, SINGLE_PASS_STEREO.
#extension GL_ARB_shader_draw_parameters : require

struct Draw {
    vec4 t0;    // xyz: node origin in eye 0 space, w: adaptive point size (px) from the selection
    vec4 t1;    // xyz: node origin in eye 1 space, w: world elevation of the node origin
    vec4 info;  // x: level, y: cloud index, z: layout code, w: unused
};
layout(std430, binding = 0) readonly buffer Draws { Draw draws[]; };

struct Cloud {
    mat4 rot[2];  // eye-from-cloud rotation (upper 3x3) per eye
    vec4 zrow;    // world elevation = dot(zrow.xyz, position) + node elevation
};
layout(std430, binding = 1) readonly buffer Clouds { Cloud clouds[]; };

uniform mat4 u_proj[2];
uniform vec2 u_eye_size;       // one eye's pixels
uniform float u_size;          // fixed point diameter (px)
uniform float u_border_shrink; // single-pass stereo: fraction of the size kept at the middle border
uniform vec2 u_elevation;      // elevation ramp min, max

#if defined VERTEX_SHADER
#ifndef SINGLE_PASS_STEREO
uniform int u_eye;
#endif
COLOR_TABLES

layout(location = 0) in vec3 in_pos;
layout(location = 1) in uint in_attr;
flat out vec3 v_color;
#ifdef PARABOLOIDS
flat out vec3 v_view;
flat out float v_radius;
flat out int v_eye;
#endif

vec3 ramp(float t) {
    float x = clamp(t, 0.0, 1.0) * float(ELEVATION_RAMP.length() - 1);
    int i = min(int(x), ELEVATION_RAMP.length() - 2);
    return mix(ELEVATION_RAMP[i], ELEVATION_RAMP[i + 1], x - float(i));
}

vec3 scheme_color(Draw d, Cloud c) {
#if EXPECT_LAYOUT != 0
    if (int(d.info.z) != EXPECT_LAYOUT) return MISMATCH_COLOR;
#endif
#if COLOR_SCHEME == 0
    return unpackUnorm4x8(in_attr).rgb;
#elif COLOR_SCHEME == 1
    return CLASS_COLORS[min(in_attr & 0xFFu, uint(CLASS_COLORS.length() - 1))];
#elif COLOR_SCHEME == 2
    return vec3(float(in_attr & 0xFFFFu) / 65535.0);
#elif COLOR_SCHEME == 3
    float z = dot(c.zrow.xyz, in_pos) + d.t1.w;
    return ramp((z - u_elevation.x) / max(u_elevation.y - u_elevation.x, 1e-6));
#elif COLOR_SCHEME == 4
    return RETURN_COLORS[min(in_attr & 0xFFu, uint(RETURN_COLORS.length() - 1))];
#else
    return LEVEL_COLORS[int(d.info.x) % LEVEL_COLORS.length()];
#endif
}

void main() {
    Draw d = draws[gl_DrawIDARB];
#ifdef SINGLE_PASS_STEREO
    int eye = gl_InstanceID;
#else
    int eye = u_eye;
#endif
    Cloud c = clouds[int(d.info.y)];
    vec3 view = mat3(c.rot[eye]) * in_pos + (eye == 0 ? d.t0.xyz : d.t1.xyz);
    vec4 clip = u_proj[eye] * vec4(view, 1.0);
#ifdef ADAPTIVE_SIZE
    // the selection's final size (services.lod.point_size already applied deepest-descendant,
    // clamp and the point_size_px scale)
    float size = clamp(d.t0.w, 0.5, 255.0);
#else
    float size = u_size;
#endif
#ifdef SINGLE_PASS_STEREO
    // paper 4.3: both eyes by instancing into a double-width target; points close to the middle
    // border shrink so they spill less into the other eye, the clip distance drops centres beyond it
    float ndc_x = clip.x / clip.w;
    float border_px = (eye == 0 ? 1.0 - ndc_x : ndc_x + 1.0) * 0.5 * u_eye_size.x;
    size *= mix(u_border_shrink, 1.0, clamp(border_px / (0.5 * size), 0.0, 1.0));
    gl_ClipDistance[0] = eye == 0 ? clip.w - clip.x : clip.w + clip.x;
    clip.x = (clip.x + (eye == 0 ? -clip.w : clip.w)) * 0.5;
#endif
    gl_Position = clip;
    gl_PointSize = size;
    v_color = scheme_color(d, c);
#ifdef PARABOLOIDS
    v_view = view;
    v_eye = eye;
    // world radius of the splat at this distance: half the size over the focal length in pixels
    v_radius = 0.5 * size * clip.w / (u_proj[eye][1][1] * 0.5 * u_eye_size.y);
#endif
}
#endif

#if defined FRAGMENT_SHADER
flat in vec3 v_color;
#ifdef PARABOLOIDS
flat in vec3 v_view;
flat in float v_radius;
flat in int v_eye;
// the written depth only moves away from the viewer (smaller in reverse-Z): lets a GPU keep a
// conservative early test; llvmpipe and older drivers test late anyway
layout(depth_less) out float gl_FragDepth;
#endif
layout(location = 0) out vec4 out_color;

void main() {
#if defined ROUND_POINTS || defined PARABOLOIDS
    vec2 pc = gl_PointCoord * 2.0 - 1.0;
    float r2 = dot(pc, pc);
#endif
#ifdef ROUND_POINTS
    if (r2 > 1.0) discard;
#endif
#ifdef PARABOLOIDS
    // paper 5.2 / Schuetz: a paraboloid facing the viewer, centre at the point, rim one radius back
    vec3 v = v_view;
    v.z -= min(r2, 1.0) * v_radius;
    vec4 clip = u_proj[v_eye] * vec4(v, 1.0);
    gl_FragDepth = clip.z / clip.w;
#endif
    out_color = vec4(v_color, 1.0);
}
#endif
