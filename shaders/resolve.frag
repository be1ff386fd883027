#version 330
// Alpha clamp after additive accumulation: a > 1 scales rgb and a by 1 / a (the colour is
// kept as the weighted mean radiance of what covers the pixel; the pixel becomes opaque).
uniform sampler2D u_accum;
out vec4 f_colour;

void main() {
    vec4 c = texelFetch(u_accum, ivec2(gl_FragCoord.xy), 0);
    f_colour = c.a > 1.0 ? c / c.a : c;
}
