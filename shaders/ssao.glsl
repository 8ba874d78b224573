// Screen-space ambient occlusion from depth alone (no normal target is allocated): view-space
// positions are rebuilt from reverse-Z depth, the normal from neighbouring depths, and a
// hemisphere of u_samples points of radius u_radius (metres) is tested against the depth buffer.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
#include "_post_common.glsl"
uniform sampler2D u_color;
uniform sampler2D u_depth;
uniform vec4 u_pinfo[2];       // per eye: P00, P11, P02, P12 of the projection
uniform float u_radius;
uniform int u_samples;
uniform vec3 u_kernel[64];     // hemisphere samples (z up), lengths in (0, 1]
#ifndef NORMAL_PX
#define NORMAL_PX 3
#endif
layout(location = 0) out vec4 out_color;

int g_eye;
ivec2 g_size;

vec3 view_pos(ivec2 q, float depth) {
    vec2 ndc = (vec2(q - g_lo) + 0.5) / vec2(g_hi - g_lo + 1) * 2.0 - 1.0;
    float z = -u_near / depth;
    vec4 p = u_pinfo[g_eye];
    return vec3(-z * (ndc.x + p.z) / p.x, -z * (ndc.y + p.w) / p.y, z);
}

ivec2 to_px(vec3 v) {
    vec4 p = u_pinfo[g_eye];
    vec2 ndc = vec2(p.x * v.x + p.z * v.z, p.y * v.y + p.w * v.z) / -v.z;
    return g_lo + ivec2(floor((ndc * 0.5 + 0.5) * vec2(g_hi - g_lo + 1)));
}

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    g_size = textureSize(u_color, 0);
    eye_bounds(px, g_size);
    g_eye = px.x >= u_eye_width ? 1 : 0;
    vec4 c = texelFetch(u_color, px, 0);
    float d = texelFetch(u_depth, px, 0).r;
    if (d <= 0.0) { out_color = c; return; }
    vec3 P = view_pos(px, d);
    // normal from the neighbour with the smaller depth step on each axis, NORMAL_PX away: splats
    // are flat screen-aligned squares, so adjacent pixels of one splat would give the splat's
    // (camera-facing) normal instead of the surface's
    vec3 dx, dy;
    {
        const int k = NORMAL_PX;
        ivec2 r = clamp_px(px + ivec2(k, 0)), l = clamp_px(px - ivec2(k, 0));
        ivec2 u = clamp_px(px + ivec2(0, k)), b = clamp_px(px - ivec2(0, k));
        float dr = texelFetch(u_depth, r, 0).r, dl = texelFetch(u_depth, l, 0).r;
        float du = texelFetch(u_depth, u, 0).r, db = texelFetch(u_depth, b, 0).r;
        vec3 pr = dr > 0.0 ? view_pos(r, dr) - P : vec3(1e9);
        vec3 pl = dl > 0.0 ? P - view_pos(l, dl) : vec3(1e9);
        vec3 pu = du > 0.0 ? view_pos(u, du) - P : vec3(1e9);
        vec3 pb = db > 0.0 ? P - view_pos(b, db) : vec3(1e9);
        dx = abs(pr.z) < abs(pl.z) ? pr : pl;
        dy = abs(pu.z) < abs(pb.z) ? pu : pb;
    }
    // no surface neighbour on an axis (sparse points, silhouette): no normal, so no occlusion
    // estimate - guessing one (e.g. facing the camera) darkens grazing surfaces in bands
    if (dot(dx, dx) > 1e17 || dot(dy, dy) > 1e17) { out_color = c; return; }
    vec3 n = normalize(cross(dx, dy));
    if (any(isnan(n))) { out_color = c; return; }
    if (dot(n, -P) < 0.0) n = -n;
    // per-pixel rotation of the kernel (interleaved hash) against banding
    float ang = fract(52.9829189 * fract(0.06711056 * float(px.x) + 0.00583715 * float(px.y))) * 6.2831853;
    vec3 t0 = normalize(abs(n.x) < 0.9 ? cross(n, vec3(1, 0, 0)) : cross(n, vec3(0, 1, 0)));
    vec3 b0 = cross(n, t0);
    vec3 t = t0 * cos(ang) + b0 * sin(ang);
    vec3 b = cross(n, t);
    float occ = 0.0;
    for (int i = 0; i < u_samples; ++i) {
        vec3 k = u_kernel[i];
        vec3 s = P + (t * k.x + b * k.y + n * k.z) * u_radius;
        if (s.z >= -u_near) continue;
        ivec2 q = to_px(s);
        if (q != clamp_px(q)) continue;
        float dq = texelFetch(u_depth, q, 0).r;
        if (dq <= 0.0) continue;
        float sz = -u_near / dq;                 // scene depth (view z) at the sample's pixel
        float range = smoothstep(0.0, 1.0, u_radius / max(abs(P.z - sz), 1e-6));
        occ += (sz >= s.z + 0.02 * u_radius ? 1.0 : 0.0) * range;
    }
    float ao = 1.0 - occ / float(u_samples);
    out_color = vec4(c.rgb * ao, c.a);
}
#endif
