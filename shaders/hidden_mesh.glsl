// Hidden-area mask (paper 4.1): the HMD's hidden-area triangles at the closest depth (1.0 in
// reverse-Z), drawn black (opaque); every later point fragment there fails the depth test early.
#if defined VERTEX_SHADER
layout(location = 0) in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 1.0, 1.0); }
#endif
#if defined FRAGMENT_SHADER
layout(location = 0) out vec4 out_color;
void main() { out_color = vec4(0.0, 0.0, 0.0, 1.0); }
#endif
