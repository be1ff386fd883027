// Fragment helpers: scene-depth occlusion.
uniform sampler2D u_depth;  // R32F planar scene z [m]; "no surface" is stored as 3e38

bool occluded(float z_m) {
    return z_m > texelFetch(u_depth, ivec2(gl_FragCoord.xy), 0).r;
}
