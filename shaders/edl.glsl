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

// log2 distance of neighbour i on the circle; <0 = none (masked), +inf stand-in for background
float neighbour(ivec2 px, int i, out bool valid, out bool sky) {
    float a = float(i) * 0.78539816;
    ivec2 q = clamp_px(px + ivec2(round(vec2(cos(a), sin(a)) * u_radius)));
    float dq = texelFetch(u_depth, q, 0).r;
    valid = dq > 0.0 && dq < MASK_DEPTH;
    sky = dq <= 0.0;
    return valid ? log2(u_near / dq) : 0.0;
}

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    eye_bounds(px, textureSize(u_color, 0));
    vec4 c = texelFetch(u_color, px, 0);
    float d = texelFetch(u_depth, px, 0).r;
    if (d >= MASK_DEPTH) { out_color = c; return; }
    float sum = 0.0;
    if (d <= 0.0) {
        // background: Potree's outline, 100 per neighbour on a point -> dark rim around the cloud
        int n = 0;
        for (int i = 0; i < 8; ++i) {
            bool v, s;
            neighbour(px, i, v, s);
            n += v ? 1 : 0;
        }
        if (n == 0) { out_color = c; return; }
        sum = 100.0 * float(n);
    } else {
        float l = log2(u_near / d);
        for (int i = 0; i < 4; ++i) {
            bool va, sa, vb, sb;
            float la = neighbour(px, i, va, sa);
            float lb = neighbour(px, i + 4, vb, sb);
            if (va && vb) sum += 2.0 * max(0.0, l - 0.5 * (la + lb) - EDL_TOLERANCE);
            else if (va) sum += max(0.0, l - la - 2.0 * EDL_TOLERANCE);
            else if (vb) sum += max(0.0, l - lb - 2.0 * EDL_TOLERANCE);
        }
    }
    float shade = exp(-sum / 8.0 * 300.0 * u_strength);
    out_color = vec4(c.rgb * shade, c.a);
}
#endif
