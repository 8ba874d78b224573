// Measurement labels: text quads in pixels of the final double-width image, laid out on the CPU
// (services/render/pipeline/labels.py) around each eye's projection of the measurement's midpoint.
// A glyph samples the atlas's coverage; a quad whose u is negative is the label's solid backdrop.
// No depth test: a label is read, not occluded.
uniform vec2 u_target_size;    // the double-width image, pixels
uniform sampler2D u_atlas;     // glyph coverage (red channel), rows top to bottom

#if defined VERTEX_SHADER
layout(location = 0) in vec2 in_px;           // pixel position, origin bottom left
layout(location = 1) in vec2 in_uv;           // atlas coordinates, u < 0: solid
layout(location = 2) in vec4 in_color;
out vec2 v_uv;
out vec4 v_color;

void main() {
    gl_Position = vec4(in_px / u_target_size * 2.0 - 1.0, 0.0, 1.0);
    v_uv = in_uv;
    v_color = in_color;
}
#endif

#if defined FRAGMENT_SHADER
in vec2 v_uv;
in vec4 v_color;
layout(location = 0) out vec4 out_color;

void main() {
    float a = v_uv.x < 0.0 ? 1.0 : texture(u_atlas, v_uv).r;
    if (a <= 0.0) discard;
    out_color = vec4(v_color.rgb, v_color.a * a);
}
#endif
