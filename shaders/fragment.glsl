// Fragment helpers: scene-depth occlusion and exact bilinear lookups with texelFetch
// (the same arithmetic as compositor/render/reference.py, on every GL implementation).
uniform sampler2D u_depth;  // R32F planar scene z [m]; "no surface" is stored as 3e38

bool occluded(float z_m) {
    return z_m > texelFetch(u_depth, ivec2(gl_FragCoord.xy), 0).r;
}

// Bilinear, clamp-to-edge; x, y in texel units with texel centres at integer + 0.5.
vec4 bilinear_array(sampler2DArray tex, int layer, vec2 xy) {
    ivec2 size = textureSize(tex, 0).xy;
    vec2 st = xy - 0.5;
    vec2 f0 = floor(st);
    vec2 fr = st - f0;
    ivec2 i0 = clamp(ivec2(f0), ivec2(0), size - 1);
    ivec2 i1 = clamp(ivec2(f0) + 1, ivec2(0), size - 1);
    vec4 a = texelFetch(tex, ivec3(i0.x, i0.y, layer), 0);
    vec4 b = texelFetch(tex, ivec3(i1.x, i0.y, layer), 0);
    vec4 c = texelFetch(tex, ivec3(i0.x, i1.y, layer), 0);
    vec4 d = texelFetch(tex, ivec3(i1.x, i1.y, layer), 0);
    return mix(mix(a, b, fr.x), mix(c, d, fr.x), fr.y);
}

vec4 bilinear_2d(sampler2D tex, vec2 xy) {
    ivec2 size = textureSize(tex, 0);
    vec2 st = xy - 0.5;
    vec2 f0 = floor(st);
    vec2 fr = st - f0;
    ivec2 i0 = clamp(ivec2(f0), ivec2(0), size - 1);
    ivec2 i1 = clamp(ivec2(f0) + 1, ivec2(0), size - 1);
    vec4 a = texelFetch(tex, ivec2(i0.x, i0.y), 0);
    vec4 b = texelFetch(tex, ivec2(i1.x, i0.y), 0);
    vec4 c = texelFetch(tex, ivec2(i0.x, i1.y), 0);
    vec4 d = texelFetch(tex, ivec2(i1.x, i1.y), 0);
    return mix(mix(a, b, fr.x), mix(c, d, fr.x), fr.y);
}
