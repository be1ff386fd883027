#version 330
// The whole composite in one full-screen pass: background (linear float, or integer codes
// decoded through the exact table of compositor/io/_transfer.py), then up to four
// premultiplied layers "over" it (layer 0 in front; a layer with a > 1 is normalised
// first), then either linear float out or integer codes: encode (sRGB / BT.709 / identity),
// clip to [0, 1], round half up, as encode_integers does, written to an integer target.
// Specialised at compile time (the renderer prepends the #defines): N_LAYERS 0..4,
// ENCODED_IN 0/1 (linear float or integer-code background), TRANSFER_OUT -1 (linear float
// out), 0 linear, 1 sRGB, 2 BT.709 codes; CODE_MAX 255 or 65535 (8- or 16-bit codes).
// POINTS_LAYER: the layer (0..3) that also gets the point energies of sub-pixel droplets,
// u_points x u_point_rgba (compositor/render/_prep.py point_energy_map), before its alpha
// normalisation; -1 for none.
// Software GL runs both sides of run-time branches, hence the specialisation.
#ifndef N_LAYERS
#define N_LAYERS 0
#endif
#ifndef ENCODED_IN
#define ENCODED_IN 0
#endif
#ifndef TRANSFER_OUT
#define TRANSFER_OUT -1
#endif
#ifndef CODE_MAX
#define CODE_MAX 255
#endif
#ifndef POINTS_LAYER
#define POINTS_LAYER -1
#endif
#if ENCODED_IN == 1
uniform usampler2D u_background;  // RGB8UI / RGB16UI codes
uniform sampler2D u_lut;          // R32F, 256 x (CODE_MAX + 1) / 256: linear of code
                                  // at texel (code & 255, code >> 8)
#else
uniform sampler2D u_background;   // RGB32F linear
#endif
uniform sampler2D u_layer0;
uniform sampler2D u_layer1;
uniform sampler2D u_layer2;
uniform sampler2D u_layer3;
uniform sampler2D u_points;   // R32F point energies
uniform vec4 u_point_rgba;    // what a unit of point energy adds (mean premultiplied sprite)
uniform float u_srgb_linear_break;
uniform float u_srgb_slope;
uniform float u_srgb_offset;
uniform float u_srgb_gamma;
uniform float u_rec709_linear_break;
uniform float u_rec709_slope;
uniform float u_rec709_alpha;
uniform float u_rec709_exponent;

#if TRANSFER_OUT < 0
out vec4 f_colour;
#else
out uvec4 f_codes;
#endif

vec3 over(sampler2D layer, vec3 behind) {
    vec4 c = texelFetch(layer, ivec2(gl_FragCoord.xy), 0);
    if (c.a > 1.0) c /= c.a;
    return c.rgb + (1.0 - c.a) * behind;
}

vec3 over_with_points(sampler2D layer, vec3 behind) {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec4 c = texelFetch(layer, px, 0) + texelFetch(u_points, px, 0).r * u_point_rgba;
    if (c.a > 1.0) c /= c.a;
    return c.rgb + (1.0 - c.a) * behind;
}

uint encode(float x) {
    float a = max(x, 0.0);  // the curve is mirrored below zero, then clipped: 0 either way
#if TRANSFER_OUT == 1
    a = a <= u_srgb_linear_break
        ? a * u_srgb_slope
        : (1.0 + u_srgb_offset) * pow(a, 1.0 / u_srgb_gamma) - u_srgb_offset;
#elif TRANSFER_OUT == 2
    a = a < u_rec709_linear_break
        ? a * u_rec709_slope
        : u_rec709_alpha * pow(a, u_rec709_exponent) - (u_rec709_alpha - 1.0);
#endif
    return uint(floor(clamp(a, 0.0, 1.0) * float(CODE_MAX) + 0.5));
}

#if ENCODED_IN == 1
float decode(uint code) {
    return texelFetch(u_lut, ivec2(int(code & 255u), int(code >> 8u)), 0).r;
}
#endif

void main() {
#if ENCODED_IN == 1
    uvec3 code = texelFetch(u_background, ivec2(gl_FragCoord.xy), 0).rgb;
    vec3 c = vec3(decode(code.r), decode(code.g), decode(code.b));
#else
    vec3 c = texelFetch(u_background, ivec2(gl_FragCoord.xy), 0).rgb;
#endif
#if N_LAYERS > 3
#if POINTS_LAYER == 3
    c = over_with_points(u_layer3, c);
#else
    c = over(u_layer3, c);
#endif
#endif
#if N_LAYERS > 2
#if POINTS_LAYER == 2
    c = over_with_points(u_layer2, c);
#else
    c = over(u_layer2, c);
#endif
#endif
#if N_LAYERS > 1
#if POINTS_LAYER == 1
    c = over_with_points(u_layer1, c);
#else
    c = over(u_layer1, c);
#endif
#endif
#if N_LAYERS > 0
#if POINTS_LAYER == 0
    c = over_with_points(u_layer0, c);
#else
    c = over(u_layer0, c);
#endif
#endif
#if TRANSFER_OUT < 0
    f_colour = vec4(c, 1.0);
#else
    f_codes = uvec4(encode(c.r), encode(c.g), encode(c.b), uint(CODE_MAX));
#endif
}
