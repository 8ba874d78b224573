// Eye-dome lighting (Boucheny 2009, Potree's form): log2 of the linear view-space distance
// (reverse-Z infinite depth d = near / distance, so distance = near / d) is compared with
// neighbours on a circle of u_radius pixels of this eye's image; shade = exp(-response * 300 *
// strength) with response = sum / 8 as in Potree.
//
// Potree sums max(0, l - l_neighbour) per neighbour. That also darkens any tilted surface: on a
// plane, half the neighbours are closer by the depth gradient, and at a VR eye's wide pixels
// (~0.2 deg) a grazing terrain loses most of its light (the whole aerial scan went near black).
// Here the 8 neighbours form 4 opposite pairs and each pair contributes 2 * max(0, l - mean):
// the centre is compared with the surface through both neighbours. On a plane 1/distance is
// linear across the image, so log distance is convex and the term is 0 (flat interiors keep their
// colour at any angle); at a step edge (one neighbour closer by D, the other level) it is D, the
// same as Potree's; a pixel behind both neighbours (a gap) gets 2 D, again as in Potree.
// A splatted or point-sampled plane is a staircase, not a ramp: the winning splat's depth jumps by
// about one sample spacing (~1 % of the distance at grazing angles), which Potree's factor of 300
// turns into a ~35 % darker band. EDL_TOLERANCE (log2 units, 0.015 = 1 % in distance) is taken
// off each pair's residual, so only discontinuities larger than that darken.
// Neighbours on the background (d = 0) count as infinitely far, so they never darken a point
// (the near side of a silhouette stays lit); a pair with one such neighbour falls back to
// Potree's term for the other one. Background pixels next to points get Potree's dark outline.
// The hidden-area mask (d = 1: at the near plane) is neither shaded nor counted.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
#include "_post_common.glsl"
uniform sampler2D u_color;
uniform sampler2D u_depth;
uniform float u_radius;
uniform float u_strength;
layout(location = 0) out vec4 out_color;

const float MASK_DEPTH = 1.0;
#ifndef EDL_TOLERANCE
#define EDL_TOLERANCE 0.015
#endif

// the 8 neighbours on the circle, opposite ones 4 apart
const vec2 DIRS[8] = vec2[](vec2(1.0, 0.0), vec2(0.70710678, 0.70710678), vec2(0.0, 1.0), vec2(-0.70710678, 0.70710678),
                           vec2(-1.0, 0.0), vec2(-0.70710678, -0.70710678), vec2(0.0, -1.0), vec2(0.70710678, -0.70710678));

// depth of neighbour i; valid: on a point (neither background nor the mask)
float neighbour(ivec2 px, int i, out bool valid) {
    float dq = texelFetch(u_depth, clamp_px(px + ivec2(round(DIRS[i] * u_radius))), 0).r;
    valid = dq > 0.0 && dq < MASK_DEPTH;
    return dq;
}

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    eye_bounds(px, textureSize(u_color, 0));
    vec4 c = texelFetch(u_color, px, 0);
    float d = texelFetch(u_depth, px, 0).r;
    if (d >= MASK_DEPTH) { out_color = c; return; }
    // one pass over the 4 pairs for both cases (a divergent branch runs both sides on a SIMD
    // rasterizer): the neighbours on points, and the pairs' residuals
    int n = 0;
    float residual = 0.0;
    for (int i = 0; i < 4; ++i) {
        bool va, vb;
        float da = neighbour(px, i, va);
        float db = neighbour(px, i + 4, vb);
        n += int(va) + int(vb);
        // l - (la + lb) / 2 with l = log2(near / d) is log2(da * db / d^2) / 2, and l - la is
        // log2(da / d): one log2 per pair instead of one per neighbour
        float ratio = va && vb ? da * db / (d * d) : (va ? da : db) / d;
        if (va || vb) residual += max(0.0, log2(ratio) - 2.0 * EDL_TOLERANCE);
    }
    // background: Potree's outline, 100 per neighbour on a point -> dark rim around the cloud
    if (d <= 0.0 && n == 0) { out_color = c; return; }
    float sum = d <= 0.0 ? 100.0 * float(n) : residual;
    float shade = exp(-sum / 8.0 * 300.0 * u_strength);
    out_color = vec4(c.rgb * shade, c.a);
}
#endif
