// The second point path (DESIGN "Rendering"; config point_path = compute): a compute-shader
// rasterizer after Schuetz et al. 2021, in ONE dispatch over the frame's points. Each point (both
// eyes in the same invocation) is projected once per eye and splatted as GL_POINTS would draw it
// (a square of its size in pixels, or a disk with ROUND_POINTS, its depth offset as a paraboloid
// with PARABOLOIDS) by an atomicMax of one word per pixel whose high bits are the reverse-Z depth
// (larger = nearer, so the maximum is the depth test) and whose low bits are the colour: the
// nearest point's colour wins with its depth, no second pass over the points.
//   WORD_BITS 64: depth float bits << 32 | RGBA8 (GL_NV_shader_atomic_int64: NVIDIA), exact.
//   WORD_BITS 32: DEPTH_BITS of depth (the float bits of depths in [2^-32, 1], i.e. 5 exponent
//                 bits and DEPTH_BITS - 5 mantissa bits) << colour | colour in the remaining
//                 bits (RGB split 5-6-5 at 16 bits, 4-4-4 at 12), for drivers without 64-bit
//                 atomics (llvmpipe); bench/quality.py measures what the rounding costs.
// With MARK_TILES each point also flags the TILE x TILE squares of the image its pixels fall in
// (plain stores of 1: no atomics); resolve_compute.glsl decodes the words of the flagged tiles only into the
// g-buffer (and clears words and flags), so the hidden-area mask and the post chain run unchanged. One workgroup per drawn node:
// gl_WorkGroupID.x + u_first indexes the frame's indirect commands (count, instances, first,
// base instance = draw record, pad) and draw records (clip translation eye 0, eye 1, info), the
// same buffers GL_POINTS draws from; a node's size is the same for all its points, so the splat
// loop's bounds are uniform across the workgroup.
// Defines: WORD_BITS, DEPTH_BITS (32-bit words), TILE (the resolve's tile, pixels), COLOR_SCHEME, COLOR_TABLES, EXPECT_LAYOUT,
// ADAPTIVE_SIZE, ROUND_POINTS, PARABOLOIDS (as points.glsl), ONE_PX (fixed 1 px squares: the
// pixel the centre falls in, no splat loop), POSITIONS_TEXTURE (positions by texelFetch of an
// RGB32F buffer texture on unit 0: one vectorised fetch, where llvmpipe runs each of the three
// SSBO reads as a per-lane loop; 10 % of the 1 px pass).
#if defined COMPUTE_SHADER
#if WORD_BITS == 64
#extension GL_ARB_gpu_shader_int64 : require
#extension GL_NV_shader_atomic_int64 : require
#define WORD uint64_t
#else
#define WORD uint
#endif
layout(local_size_x = 128) in;

#ifdef POSITIONS_TEXTURE
layout(binding = 0) uniform samplerBuffer u_positions;  // bound by its unit: moderngl cannot set it
#else
layout(std430, binding = 0) readonly buffer Positions { float positions[]; };
#endif
layout(std430, binding = 1) readonly buffer Attributes { uint attributes[]; };
layout(std430, binding = 2) readonly buffer Indirect { uint commands[]; };
layout(std430, binding = 3) readonly buffer Draws { vec4 draws[]; };
// the double-width image as a buffer, row-major (SSBO atomics: on llvmpipe far cheaper than
// image atomics, which go through its texture path)
layout(std430, binding = 4) buffer Words { WORD words[]; };
layout(std430, binding = 5) writeonly buffer Tiles { uint tiles[]; };

uniform mat4 u_pr0;
uniform mat4 u_pr1;
uniform vec3 u_zrow;
uniform vec2 u_elevation;
uniform ivec2 u_eye_size;
uniform int u_eyes;
uniform uint u_first;
uniform float u_size;       // fixed point diameter (px)
uniform vec2 u_focal_px;    // per eye: pixels per unit at distance 1 (paraboloid radius)
uniform float u_near;
uniform int u_tiles_row;    // resolve tiles per row of the double-width image

COLOR_TABLES
vec3 in_pos;
uint in_attr;
vec4 in_info;
#include "_scheme.glsl"

#if WORD_BITS == 32
const uint COLOR_BITS = 32u - uint(DEPTH_BITS);
const uint B_BITS = COLOR_BITS / 3u;
const uint G_BITS = B_BITS + (COLOR_BITS % 3u >= 1u ? 1u : 0u);
const uint R_BITS = B_BITS + (COLOR_BITS % 3u >= 2u ? 1u : 0u);
const uint DEPTH_BASE = 95u << 23;  // float bits of 2^-32, the farthest depth kept apart

uint pack_color(vec3 c) {
    uvec3 m = (uvec3(1u) << uvec3(R_BITS, G_BITS, B_BITS)) - 1u;
    uvec3 q = uvec3(round(clamp(c, 0.0, 1.0) * vec3(m)));
    return (q.r << (G_BITS + B_BITS)) | (q.g << B_BITS) | q.b;
}

WORD word_of(float depth, uint color) {
    uint u = min(max(floatBitsToUint(depth), DEPTH_BASE) - DEPTH_BASE, (1u << 28) - 1u);
    return ((u >> (28u - uint(DEPTH_BITS))) << COLOR_BITS) | color;
}
#else
uint pack_color(vec3 c) { return packUnorm4x8(vec4(c, 1.0)); }

WORD word_of(float depth, uint color) { return (uint64_t(floatBitsToUint(depth)) << 32) | uint64_t(color); }
#endif

void splat(uint at, WORD word) {
    if (words[at] < word) atomicMax(words[at], word);  // the plain read skips most losers' atomics
}

// the tiles of the pixels lo..hi (inclusive, image columns): one for most points, up to 4 while a
// point is no larger than a tile (a lane-local "same tile as my last point" test costs llvmpipe
// more than the store it spares)
void mark(uvec2 lo, uvec2 hi) {
    uvec2 t0 = lo / uint(TILE), t1 = hi / uint(TILE);
    for (uint ty = t0.y; ty <= t1.y; ++ty)
        for (uint tx = t0.x; tx <= t1.x; ++tx) tiles[ty * uint(u_tiles_row) + tx] = 1u;
}

uint row;           // the image's row: u_eyes eyes wide
float size, half_size;
uint color;         // the point's packed colour

// one eye of a point: its pixels (those whose centres lie inside its square or disk, within the
// eye's half), each an atomic max of its word. llvmpipe runs both sides of every branch under a
// lane mask, so each variant holds only the code it needs (ONE_PX: no splat loop).
void draw_eye(int e, vec4 clip) {
    vec3 ndc = clip.xyz / clip.w;
    if (clip.w <= 0.0 || any(greaterThan(abs(ndc.xy), vec2(1.0))) || ndc.z > 1.0 || ndc.z < 0.0) return;
    vec2 win = (ndc.xy * 0.5 + 0.5) * vec2(u_eye_size);
    uint x0 = uint(e * u_eye_size.x);
#ifdef ONE_PX
    ivec2 px = min(ivec2(win), u_eye_size - 1);
    splat(uint(px.y) * row + x0 + uint(px.x), word_of(ndc.z, color));
#ifdef MARK_TILES
    tiles[(uint(px.y) / uint(TILE)) * uint(u_tiles_row) + (x0 + uint(px.x)) / uint(TILE)] = 1u;
#endif
#else
    ivec2 lo = max(ivec2(ceil(win - half_size - 0.5)), ivec2(0));
    ivec2 hi = min(ivec2(floor(win + half_size - 0.5)), u_eye_size - 1);
#ifdef MARK_TILES
    mark(uvec2(lo) + uvec2(x0, 0u), uvec2(max(hi, lo)) + uvec2(x0, 0u));
#endif
#if !defined ROUND_POINTS && !defined PARABOLOIDS
    WORD word = word_of(ndc.z, color);
#endif
#ifdef PARABOLOIDS
    float radius = 0.5 * size * clip.w / (e == 0 ? u_focal_px.x : u_focal_px.y);
#endif
    for (int y = lo.y; y <= hi.y; ++y) {
        for (int x = lo.x; x <= hi.x; ++x) {
#if defined ROUND_POINTS || defined PARABOLOIDS
            vec2 pc = (vec2(x, y) + 0.5 - win) / half_size;
            float r2 = dot(pc, pc);
#endif
#ifdef ROUND_POINTS
            if (r2 > 1.0) continue;
#endif
#ifdef PARABOLOIDS
            WORD word = word_of(u_near / (clip.w + min(r2, 1.0) * radius), color);
#elif defined ROUND_POINTS
            WORD word = word_of(ndc.z, color);
#endif
            splat(uint(y) * row + x0 + uint(x), word);
        }
    }
#endif
}

void main() {
    uint node = u_first + gl_WorkGroupID.x;
    uint count = commands[node * 5u];
    uint first = commands[node * 5u + 2u];
    uint rec = commands[node * 5u + 3u];
    vec4 c0 = draws[rec * 3u];
    vec4 c1 = draws[rec * 3u + 1u];
    in_info = draws[rec * 3u + 2u];
#ifdef ADAPTIVE_SIZE
    size = clamp(in_info.x, 0.5, 255.0);
#else
    size = u_size;
#endif
    size = max(size, 1.0);  // the least point size GL draws (GL_POINT_SIZE_RANGE)
    half_size = 0.5 * size;
    row = uint(u_eyes * u_eye_size.x);
    for (uint k = gl_LocalInvocationID.x; k < count; k += gl_WorkGroupSize.x) {
        uint i = first + k;
#ifdef POSITIONS_TEXTURE
        in_pos = texelFetch(u_positions, int(i)).xyz;
#else
        in_pos = vec3(positions[3u * i], positions[3u * i + 1u], positions[3u * i + 2u]);
#endif
        in_attr = attributes[i];
        color = pack_color(scheme_color());
        // both eyes' clip positions first: a matrix chosen per eye inside a loop costs llvmpipe
        // as much as the whole rest of the pass
        vec4 clip0 = u_pr0 * vec4(in_pos, 0.0) + c0;
        vec4 clip1 = u_pr1 * vec4(in_pos, 0.0) + c1;
        draw_eye(0, clip0);
        if (u_eyes > 1) draw_eye(1, clip1);
    }
}
#endif
