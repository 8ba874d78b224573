// Colour blur (paper 5.3, Fig. 7) as two separable Gaussian passes along AXIS; background pixels
// neither receive nor give colour, so silhouettes do not bleed into the sky.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
#include "_post_common.glsl"
uniform sampler2D u_color;
uniform sampler2D u_depth;
uniform int u_radius;
layout(location = 0) out vec4 out_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    eye_bounds(px, textureSize(u_color, 0));
    vec4 c = texelFetch(u_color, px, 0);
    if (texelFetch(u_depth, px, 0).r <= 0.0) { out_color = c; return; }
    float sigma = 0.5 + float(u_radius) / 1.5;
    vec4 acc = vec4(0.0);
    for (int i = -u_radius; i <= u_radius; ++i) {
        ivec2 q = clamp_px(px + AXIS * i);
        if (texelFetch(u_depth, q, 0).r <= 0.0) continue;
        float w = exp(-float(i * i) / (2.0 * sigma * sigma));
        acc += vec4(texelFetch(u_color, q, 0).rgb * w, w);
    }
    out_color = vec4(acc.rgb / acc.w, c.a);
}
#endif
