// The measuring overlay: picked-point markers (screen-space discs of a fixed pixel size) and a
// line per measurement, drawn after the post chain into the final double-width image, one eye
// half at a time. Positions arrive in *eye space*, float32, formed on the CPU in float64
// (services/render/pipeline/overlay.py): the GPU never sees a UTM-sized number.
//
// The depth test is done here against the g-buffer's reverse-Z depth (d = near / distance):
// a fragment is hidden when the scene is nearer than it by more than u_bias (relative distance),
// so a marker on its own point always shows and one behind a wall does not. A marker takes the
// scene depth at its centre pixel (the whole disc shows or hides at once); a line tests per
// fragment and draws its hidden parts faintly (u_hidden_alpha) instead of dropping them.
//
// Defines: MARKER (points, discs) or nothing (lines).
uniform mat4 u_proj;           // this eye's projection (reverse-Z, zero-to-one clip depth)
uniform sampler2D u_depth;     // g-buffer depth, double width
uniform vec2 u_eye_size;       // one eye's pixels
uniform float u_eye_x0;        // this eye's first column in the double-width image
uniform float u_bias;          // relative distance the scene may be nearer and still not hide it
uniform float u_size;          // marker diameter (px)
uniform float u_hidden_alpha;  // lines: opacity of their hidden parts

bool hidden(vec2 px, float d) {
    float ds = texelFetch(u_depth, ivec2(px), 0).r;
    return ds > d * (1.0 + u_bias);            // nearer scene: larger reverse-Z depth
}

#if defined VERTEX_SHADER
layout(location = 0) in vec3 in_pos;          // eye space
layout(location = 1) in vec4 in_color;
out vec4 v_color;
#ifdef MARKER
flat out float v_hidden;
#endif

void main() {
    vec4 clip = u_proj * vec4(in_pos, 1.0);
    gl_Position = clip;
    v_color = in_color;
#ifdef MARKER
    gl_PointSize = u_size;
    v_hidden = 1.0;
    if (clip.w > 0.0) {
        vec2 ndc = clip.xy / clip.w;
        vec2 px = (ndc * 0.5 + 0.5) * u_eye_size;
        if (all(greaterThanEqual(px, vec2(0.0))) && all(lessThan(px, u_eye_size)))
            v_hidden = hidden(px + vec2(u_eye_x0, 0.0), clip.z / clip.w) ? 1.0 : 0.0;
    }
#endif
}
#endif

#if defined FRAGMENT_SHADER
in vec4 v_color;
#ifdef MARKER
flat in float v_hidden;
#endif
layout(location = 0) out vec4 out_color;

void main() {
#ifdef MARKER
    if (v_hidden > 0.5) discard;
    float r = length(gl_PointCoord - vec2(0.5)) * u_size;      // pixels from the centre
    float outer = 0.5 * u_size;
    if (r > outer) discard;
    // a dark ring around the coloured disc: visible on bright and on dark points alike
    out_color = r > outer - 1.5 ? vec4(0.0, 0.0, 0.0, 1.0) : vec4(v_color.rgb, 1.0);
#else
    float a = hidden(gl_FragCoord.xy, gl_FragCoord.z) ? u_hidden_alpha : 1.0;
    if (a <= 0.0) discard;
    out_color = vec4(v_color.rgb, a);
#endif
}
#endif
