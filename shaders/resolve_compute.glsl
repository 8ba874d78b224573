// The compute rasterizer's buffers -> g-buffer colour + depth (a fullscreen pass, depth test
// "greater": the hidden-area mask at depth 1.0 keeps its pixels). Each pixel's depth word is
// cleared here for the next frame, so no separate clear dispatch.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
layout(std430, binding = 4) buffer DepthWords { uint depth_words[]; };
layout(std430, binding = 5) readonly buffer Colors { uint colors[]; };
uniform int u_width;               // the double-width image's row length
layout(location = 0) out vec4 out_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    uint at = uint(px.y) * uint(u_width) + uint(px.x);
    uint bits = depth_words[at];
    if (bits == 0u) discard;
    depth_words[at] = 0u;
    out_color = unpackUnorm4x8(colors[at]);
    gl_FragDepth = uintBitsToFloat(bits);
}
#endif
