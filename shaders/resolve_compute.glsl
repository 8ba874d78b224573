// The compute rasterizer's words -> g-buffer colour + depth: a fullscreen pass that writes every
// pixel (an empty word: the background colour at depth 0), so the g-buffer needs no clear first;
// the hidden-area mask is drawn after it. Read only: the words are zeroed
// after it by glClearNamedBufferData, a memset (a write per pixel here costs llvmpipe a quarter
// of this pass). Defines: WORD_BITS, DEPTH_BITS (as points_compute.glsl, which writes the words).
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
#if WORD_BITS == 64
#extension GL_ARB_gpu_shader_int64 : require
layout(std430, binding = 4) readonly buffer Words { uint64_t words[]; };
#else
layout(std430, binding = 4) readonly buffer Words { uint words[]; };
const uint COLOR_BITS = 32u - uint(DEPTH_BITS);
const uint B_BITS = COLOR_BITS / 3u;
const uint G_BITS = B_BITS + (COLOR_BITS % 3u >= 1u ? 1u : 0u);
const uint R_BITS = B_BITS + (COLOR_BITS % 3u >= 2u ? 1u : 0u);
const uint DEPTH_BASE = 95u << 23;
#endif
uniform int u_width;               // the double-width image's row length
uniform vec3 u_background;
layout(location = 0) out vec4 out_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    uint at = uint(px.y) * uint(u_width) + uint(px.x);
#if WORD_BITS == 64
    uint64_t word = words[at];
    if (word == 0ul) {
        out_color = vec4(u_background, 1.0);
        gl_FragDepth = 0.0;
        return;
    }
    out_color = unpackUnorm4x8(uint(word & 0xFFFFFFFFul));
    gl_FragDepth = uintBitsToFloat(uint(word >> 32));
#else
    uint word = words[at];
    if (word == 0u) {
        out_color = vec4(u_background, 1.0);
        gl_FragDepth = 0.0;
        return;
    }
    uvec3 m = (uvec3(1u) << uvec3(R_BITS, G_BITS, B_BITS)) - 1u;
    uvec3 q = uvec3(word >> (G_BITS + B_BITS), word >> B_BITS, word) & m;
    out_color = vec4(vec3(q) / vec3(m), 1.0);
    // the middle of the depth's rounding interval
    uint shift = 28u - uint(DEPTH_BITS);
    uint u = ((word >> COLOR_BITS) << shift) | ((1u << shift) >> 1);
    gl_FragDepth = uintBitsToFloat(u + DEPTH_BASE);
#endif
}
#endif
