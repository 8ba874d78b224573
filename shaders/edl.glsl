// Eye-dome lighting (Boucheny 2009, as in Potree): compare log2 distances with neighbours on a
// circle of u_radius pixels; a pixel behind its neighbours is darkened, a flat region is not.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
#include "_post_common.glsl"
uniform sampler2D u_color;
uniform sampler2D u_depth;
uniform float u_radius;
uniform float u_strength;
layout(location = 0) out vec4 out_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    eye_bounds(px, textureSize(u_color, 0));
    vec4 c = texelFetch(u_color, px, 0);
    float d = texelFetch(u_depth, px, 0).r;
    if (d <= 0.0) { out_color = c; return; }
    float l = log2(u_near / d);
    float sum = 0.0;
    for (int i = 0; i < 8; ++i) {
        float a = float(i) * 0.78539816;
        ivec2 q = clamp_px(px + ivec2(round(vec2(cos(a), sin(a)) * u_radius)));
        float dq = texelFetch(u_depth, q, 0).r;
        if (dq > 0.0) sum += max(0.0, l - log2(u_near / dq));
    }
    float shade = exp(-sum / 8.0 * 300.0 * u_strength);
    out_color = vec4(c.rgb * shade, c.a);
}
#endif
