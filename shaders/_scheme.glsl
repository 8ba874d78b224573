// The colour of one point by COLOR_SCHEME, shared by the GL_POINTS vertex shader and the compute
// rasterizer. Expects in the including scope: COLOR_TABLES expanded, in_attr (uint attribute
// word), in_pos (node-relative position), in_info (size, elevation, level, layout code), u_zrow,
// u_elevation.
vec3 ramp(float t) {
    float x = clamp(t, 0.0, 1.0) * float(ELEVATION_RAMP.length() - 1);
    int i = min(int(x), ELEVATION_RAMP.length() - 2);
    return mix(ELEVATION_RAMP[i], ELEVATION_RAMP[i + 1], x - float(i));
}

vec3 scheme_color() {
#if EXPECT_LAYOUT != 0
    if (int(in_info.w) != EXPECT_LAYOUT) return MISMATCH_COLOR;
#endif
#if COLOR_SCHEME == 0
    return unpackUnorm4x8(in_attr).rgb;
#elif COLOR_SCHEME == 1
    return CLASS_COLORS[min(in_attr & 0xFFu, uint(CLASS_COLORS.length() - 1))];
#elif COLOR_SCHEME == 2
    return vec3(float(in_attr & 0xFFFFu) / 65535.0);
#elif COLOR_SCHEME == 3
    float z = dot(u_zrow, in_pos) + in_info.y;
    return ramp((z - u_elevation.x) / max(u_elevation.y - u_elevation.x, 1e-6));
#elif COLOR_SCHEME == 4
    return RETURN_COLORS[min(in_attr & 0xFFu, uint(RETURN_COLORS.length() - 1))];
#else
    return LEVEL_COLORS[int(in_info.z) % LEVEL_COLORS.length()];
#endif
}

