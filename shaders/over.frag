#version 330
// One premultiplied layer; blending (ONE, ONE_MINUS_SRC_ALPHA) makes dst = L + (1 - L.a) dst.
uniform sampler2D u_layer;
out vec4 f_colour;

void main() {
    vec4 c = texelFetch(u_layer, ivec2(gl_FragCoord.xy), 0);
    f_colour = c.a > 1.0 ? c / c.a : c;
}
