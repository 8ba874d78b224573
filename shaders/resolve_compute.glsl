// The compute rasterizer's images -> g-buffer colour + depth (a fullscreen pass, depth test
// "greater": the hidden-area mask at depth 1.0 and nearer GL-drawn content keep their pixels).
// Each pixel's depth word is cleared here for the next frame, so no separate clear dispatch.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
layout(r32ui, binding = 0) uniform uimage2D u_depth_img;
layout(rgba8, binding = 1) readonly uniform image2D u_color_img;
layout(location = 0) out vec4 out_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    uint bits = imageLoad(u_depth_img, px).r;
    if (bits == 0u) discard;
    imageStore(u_depth_img, px, uvec4(0u));
    out_color = imageLoad(u_color_img, px);
    gl_FragDepth = uintBitsToFloat(bits);
}
#endif
