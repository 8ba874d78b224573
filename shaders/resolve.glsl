// Multisample resolve (paper 5.4): colour is the mean of the samples, depth the closest sample
// (reverse-Z: the largest), written to the single-sample g-buffer for the post passes.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
uniform sampler2DMS u_color;
uniform sampler2DMS u_depth;
uniform int u_samples;
layout(location = 0) out vec4 out_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec4 acc = vec4(0.0);
    float d = 0.0;
    for (int i = 0; i < u_samples; ++i) {
        acc += texelFetch(u_color, px, i);
        d = max(d, texelFetch(u_depth, px, i).r);
    }
    out_color = acc / float(u_samples);
    gl_FragDepth = d;
}
#endif
