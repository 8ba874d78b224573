// Shared by the post passes on the double-width stereo image: fetches clamp to the fragment's own
// eye half, so no kernel reads across the middle border. Reverse-Z infinite depth: 0 is the
// background, a point at distance d has depth near / d.
uniform int u_eye_width;
uniform float u_near;

ivec2 g_lo;
ivec2 g_hi;

void eye_bounds(ivec2 px, ivec2 size) {
    int x0 = px.x >= u_eye_width ? u_eye_width : 0;
    g_lo = ivec2(x0, 0);
    g_hi = ivec2(min(x0 + u_eye_width, size.x) - 1, size.y - 1);
}

ivec2 clamp_px(ivec2 q) { return clamp(q, g_lo, g_hi); }

// distance to the viewer; background = +inf stand-in
float dist_of(float depth) { return depth > 0.0 ? u_near / depth : 1e30; }
