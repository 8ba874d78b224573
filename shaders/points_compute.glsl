// The second point path (DESIGN "Rendering"; config point_path = compute): a compute-shader
// rasterizer of 1 px points, after Schuetz et al. 2021. Two dispatches over the same points:
//   PASS 1: each point's reverse-Z depth as uint bits (positive floats order like their bits) into
//           a uint buffer with atomicMax (reverse-Z: larger = nearer), i.e. a depth test
//           without any fixed-function rasterizer;
//   PASS 2: the point whose depth equals the winner writes its colour (ties: same depth, any).
// Then resolve_compute.glsl moves both into the g-buffer, so the post chain runs unchanged.
// One workgroup per drawn node: gl_WorkGroupID.x + u_first indexes the frame's indirect
// commands (count, instances, first, base instance = draw record, pad) and draw records (clip
// translation eye 0, eye 1, info), the same buffers GL_POINTS draws from.
// Defines: PASS (1 or 2), COLOR_SCHEME, COLOR_TABLES, EXPECT_LAYOUT (as points.glsl).
#if defined COMPUTE_SHADER
layout(local_size_x = 128) in;

layout(std430, binding = 0) readonly buffer Positions { float positions[]; };
layout(std430, binding = 1) readonly buffer Attributes { uint attributes[]; };
layout(std430, binding = 2) readonly buffer Indirect { uint commands[]; };
layout(std430, binding = 3) readonly buffer Draws { vec4 draws[]; };
// the double-width image as buffers, row-major (SSBO atomics: on llvmpipe far cheaper than image
// atomics, which go through its texture path)
layout(std430, binding = 4) buffer DepthWords { uint depth_words[]; };
#if PASS == 2
layout(std430, binding = 5) writeonly buffer Colors { uint colors[]; };
#endif

uniform mat4 u_pr0;
uniform mat4 u_pr1;
uniform vec3 u_zrow;
uniform vec2 u_elevation;
uniform ivec2 u_eye_size;
uniform int u_eyes;
uniform uint u_first;

COLOR_TABLES
vec3 in_pos;
uint in_attr;
vec4 in_info;
#include "_scheme.glsl"

void main() {
    uint node = u_first + gl_WorkGroupID.x;
    uint count = commands[node * 5u];
    uint first = commands[node * 5u + 2u];
    uint rec = commands[node * 5u + 3u];
    vec4 c0 = draws[rec * 3u];
    vec4 c1 = draws[rec * 3u + 1u];
    in_info = draws[rec * 3u + 2u];
    for (uint k = gl_LocalInvocationID.x; k < count; k += gl_WorkGroupSize.x) {
        uint i = first + k;
        in_pos = vec3(positions[3u * i], positions[3u * i + 1u], positions[3u * i + 2u]);
        for (int e = 0; e < u_eyes; ++e) {
            vec4 clip = e == 0 ? u_pr0 * vec4(in_pos, 0.0) + c0 : u_pr1 * vec4(in_pos, 0.0) + c1;
            if (clip.w <= 0.0) continue;
            vec3 ndc = clip.xyz / clip.w;
            if (any(greaterThan(abs(ndc.xy), vec2(1.0))) || ndc.z > 1.0 || ndc.z < 0.0) continue;
            ivec2 px = min(ivec2(floor((ndc.xy * 0.5 + 0.5) * vec2(u_eye_size))), u_eye_size - 1);
            uint at = uint(px.y) * uint(u_eyes * u_eye_size.x) + uint(px.x + e * u_eye_size.x);  // the image is u_eyes wide
            uint bits = floatBitsToUint(ndc.z);
#if PASS == 1
            atomicMax(depth_words[at], bits);
#else
            if (depth_words[at] == bits) {
                in_attr = attributes[i];
                colors[at] = packUnorm4x8(vec4(scheme_color(), 1.0));
            }
#endif
        }
    }
}
#endif
