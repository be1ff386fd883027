#version 330
#include "camera.glsl"
#include "fragment.glsl"

in float v_z;
flat in vec4 v_colour;

out vec4 f_colour;

void main() {
    if (occluded(v_z)) discard;
    f_colour = v_colour;
}
