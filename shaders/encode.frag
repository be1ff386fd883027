#version 330
// Linear light -> 8-bit codes: encode (sRGB / BT.709 / identity), clip to [0, 1], round
// half up, as compositor/io/_transfer.py encode_integers does. The output q / 255 is
// exactly representable, so the unorm8 conversion of any GL implementation returns q.
uniform sampler2D u_linear;
uniform int u_transfer;  // 0 linear, 1 sRGB, 2 BT.709
uniform float u_srgb_linear_break;
uniform float u_srgb_slope;
uniform float u_srgb_offset;
uniform float u_srgb_gamma;
uniform float u_rec709_linear_break;
uniform float u_rec709_slope;
uniform float u_rec709_alpha;
uniform float u_rec709_exponent;
out vec4 f_colour;

float encode(float x) {
    float a = max(x, 0.0);  // mirrored curve below zero, then clipped: 0 either way
    if (u_transfer == 1) {
        a = a <= u_srgb_linear_break ? a * u_srgb_slope
                                     : (1.0 + u_srgb_offset) * pow(a, 1.0 / u_srgb_gamma) - u_srgb_offset;
    } else if (u_transfer == 2) {
        a = a < u_rec709_linear_break ? a * u_rec709_slope
                                      : u_rec709_alpha * pow(a, u_rec709_exponent) - (u_rec709_alpha - 1.0);
    }
    return floor(clamp(a, 0.0, 1.0) * 255.0 + 0.5) / 255.0;
}

void main() {
    vec3 c = texelFetch(u_linear, ivec2(gl_FragCoord.xy), 0).rgb;
    f_colour = vec4(encode(c.r), encode(c.g), encode(c.b), 1.0);
}
