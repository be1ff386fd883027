#version 330
// Background into the compositing target: linear float, or 8-bit codes through the exact
// decode table of compositor/io/_transfer.py (u_lut[code] = linear value).
uniform sampler2D u_background;
uniform sampler2D u_lut;  // (256, 1) R32F
uniform int u_encoded;    // 0: u_background is linear float; 1: unorm8 codes
out vec4 f_colour;

void main() {
    vec3 c = texelFetch(u_background, ivec2(gl_FragCoord.xy), 0).rgb;
    if (u_encoded == 1) {
        ivec3 code = ivec3(floor(c * 255.0 + 0.5));
        c = vec3(texelFetch(u_lut, ivec2(code.r, 0), 0).r,
                 texelFetch(u_lut, ivec2(code.g, 0), 0).r,
                 texelFetch(u_lut, ivec2(code.b, 0), 0).r);
    }
    f_colour = vec4(c, 1.0);
}
