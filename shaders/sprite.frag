#version 330
#include "camera.glsl"
#include "fragment.glsl"

uniform sampler2D u_sprite;  // (s, s) premultiplied RGBA over [-1, 1]^2 of the drawn radius, LINEAR

flat in vec2 v_centre_px;
flat in vec2 v_half_px;
flat in float v_z;
flat in float v_weight;

out vec4 f_colour;

void main() {
    vec2 off = (gl_FragCoord.xy - v_centre_px) / v_half_px;
    if (abs(off.x) > 1.0 || abs(off.y) > 1.0) discard;
    if (occluded(v_z)) discard;
    f_colour = v_weight * texture(u_sprite, (off + 1.0) * 0.5);  // bilinear, clamp-to-edge
}
