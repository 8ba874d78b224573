// Copies one eye's half of the double-width image into that eye's own texture for submission.
#include "_fullscreen.glsl"
#if defined FRAGMENT_SHADER
uniform sampler2D u_color;
uniform int u_offset;
layout(location = 0) out vec4 out_color;

void main() {
    out_color = texelFetch(u_color, ivec2(gl_FragCoord.xy) + ivec2(u_offset, 0), 0);
}
#endif
