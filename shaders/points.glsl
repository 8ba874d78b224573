// The point pass: every resident node of a cloud in one glMultiDrawArraysIndirect. Per-node data
// arrives as instanced vertex attributes (each command's base instance = its draw record; with
// single-pass stereo the divisor is 2, so both eye instances read the same record).
// Positions are float32 relative to the node; the node origin in clip space was formed in float64
// on the CPU (frame.py), so the GPU never adds large numbers (no jitter at UTM scale).
//
// Defines: COLOR_SCHEME (0 rgb, 1 classification, 2 intensity, 3 elevation, 4 return_number,
// 5 level), COLOR_TABLES (constant arrays from colors.py), EXPECT_LAYOUT (layout code the scheme
// reads), ADAPTIVE_SIZE, ROUND_POINTS, PARABOLOIDS, SINGLE_PASS_STEREO.

uniform mat4 u_pr0;            // clip-from-node rotation, eye 0 (proj * view * model, no translation)
uniform mat4 u_pr1;            // eye 1
uniform vec3 u_zrow;           // world elevation = dot(u_zrow, position) + node elevation
uniform vec2 u_eye_size;       // one eye's pixels
uniform float u_size;          // fixed point diameter (px)
uniform float u_border_shrink; // single-pass stereo: fraction of the size kept at the middle border
uniform vec2 u_elevation;      // elevation ramp min, max
uniform vec2 u_focal_px;       // per eye: P[1][1] * height / 2 (pixels per unit at distance 1)
uniform float u_near;

#if defined VERTEX_SHADER
#ifndef SINGLE_PASS_STEREO
uniform int u_eye;
#endif
COLOR_TABLES

layout(location = 0) in vec3 in_pos;
layout(location = 1) in uint in_attr;
layout(location = 2) in vec4 in_c0;     // node origin in clip space, eye 0 (instanced)
layout(location = 3) in vec4 in_c1;     // eye 1
layout(location = 4) in vec4 in_info;   // adaptive size (px), elevation, level, layout code
flat out vec3 v_color;
#ifdef PARABOLOIDS
flat out float v_w;
flat out float v_radius;
#endif

#include "_scheme.glsl"

void main() {
#ifdef SINGLE_PASS_STEREO
    int eye = gl_InstanceID;
#else
    int eye = u_eye;
#endif
    vec4 clip = eye == 0 ? u_pr0 * vec4(in_pos, 0.0) + in_c0 : u_pr1 * vec4(in_pos, 0.0) + in_c1;
#ifdef ADAPTIVE_SIZE
    // the selection's final size (services.lod.point_size already applied deepest-descendant,
    // clamp and the point_size_px scale)
    float size = clamp(in_info.x, 0.5, 255.0);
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
    v_color = scheme_color();
#ifdef PARABOLOIDS
    v_w = clip.w;
    // world radius of the splat at this distance: half the size over the focal length in pixels
    v_radius = 0.5 * size * clip.w / (eye == 0 ? u_focal_px.x : u_focal_px.y);
#endif
}
#endif

#if defined FRAGMENT_SHADER
flat in vec3 v_color;
#ifdef PARABOLOIDS
flat in float v_w;
flat in float v_radius;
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
    // paper 5.2 / Schuetz: a paraboloid facing the viewer, centre at the point, rim one radius
    // back. Infinite reverse-Z: depth = near / w, and moving back along the view axis adds to w.
    gl_FragDepth = u_near / (v_w + min(r2, 1.0) * v_radius);
#endif
    out_color = vec4(v_color, 1.0);
}
#endif
