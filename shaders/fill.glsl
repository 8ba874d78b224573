// Hole filling (paper 5.3 / Fig. 6, after Dobrev et al.), one of two separable 1-D passes
// (AXIS = ivec2(1,0) then ivec2(0,1)). A pixel is a hole when at least u_min_neighbors
// neighbours along the axis are significantly closer (relative distance difference above
// u_threshold; the background counts as infinitely far). A hole takes the depth of its closest
// neighbour and the mean colour of the neighbours near that closest depth.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
#include "_post_common.glsl"
uniform sampler2D u_color;
uniform sampler2D u_depth;
uniform int u_half;            // kernel half width (kernel = 2 * u_half + 1)
uniform float u_threshold;
uniform int u_min_neighbors;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    eye_bounds(px, textureSize(u_color, 0));
    vec4 c = texelFetch(u_color, px, 0);
    float d = texelFetch(u_depth, px, 0).r;
    float dist = dist_of(d);
    int closer = 0;
    float best = d;
    for (int i = -u_half; i <= u_half; ++i) {
        if (i == 0) continue;
        ivec2 q = clamp_px(px + AXIS * i);
        if (q == px) continue;
        float dq = texelFetch(u_depth, q, 0).r;
        if (dq <= 0.0) continue;
        if ((dist - u_near / dq) > u_threshold * (u_near / dq)) {
            closer += 1;
            best = max(best, dq);
        }
    }
    if (closer >= u_min_neighbors) {
        vec4 acc = vec4(0.0);
        float bd = u_near / best;
        for (int i = -u_half; i <= u_half; ++i) {
            ivec2 q = clamp_px(px + AXIS * i);
            float dq = texelFetch(u_depth, q, 0).r;
            if (dq > 0.0 && abs(u_near / dq - bd) <= u_threshold * bd) acc += vec4(texelFetch(u_color, q, 0).rgb, 1.0);
        }
        out_color = vec4(acc.rgb / max(acc.w, 1.0), 1.0);
        out_depth = best;
    } else {
        out_color = c;
        out_depth = d;
    }
}
#endif
