// The benchmark floor: the same points as one plain GL_POINTS draw, pre-transformed to one
// float32 frame, fixed size, rgba8 colour, no g-buffer, no post-processing.
#if defined VERTEX_SHADER
uniform mat4 u_mvp;
uniform float u_size;
layout(location = 0) in vec3 in_pos;
layout(location = 1) in uint in_attr;
flat out vec3 v_color;
void main() {
    gl_Position = u_mvp * vec4(in_pos, 1.0);
    gl_PointSize = u_size;
    v_color = unpackUnorm4x8(in_attr).rgb;
}
#endif
#if defined FRAGMENT_SHADER
flat in vec3 v_color;
layout(location = 0) out vec4 out_color;
void main() { out_color = vec4(v_color, 1.0); }
#endif
