#version 330
#include "camera.glsl"
#include "fragment.glsl"

uniform sampler2D u_sprite;  // (s, s) premultiplied RGBA over [-1, 1]^2 of the drawn radius

flat in vec2 v_centre_px;
flat in vec2 v_half_px;
flat in float v_z;
flat in float v_weight;

out vec4 f_colour;

void main() {
    vec2 off = (gl_FragCoord.xy - v_centre_px) / v_half_px;
    if (abs(off.x) > 1.0 || abs(off.y) > 1.0) discard;
    if (occluded(v_z)) discard;
    vec2 size = vec2(textureSize(u_sprite, 0));
    f_colour = v_weight * bilinear_2d(u_sprite, (off + 1.0) * 0.5 * size);
}
