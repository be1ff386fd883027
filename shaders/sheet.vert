#version 330
// Thin water sheets (crowns): perspective triangles, clipped by GL at the near plane.
#include "camera.glsl"

uniform float u_near_m;

in vec3 in_position;
in vec3 in_colour;  // premultiplied: radiance * alpha
in float in_alpha;

out float v_z;
flat out vec4 v_colour;

void main() {
    vec3 p = in_position;
    // x_ndc = (2 (fx x + cx z) / W - z) / z; clip z in [-w, w] <=> z >= near
    gl_Position = vec4(2.0 * (u_focal_px * p.xy + u_centre_px * p.z) / u_size_px - p.z,
                       p.z - 2.0 * u_near_m, p.z);
    v_z = p.z;  // perspective-correct interpolation of planar z is exact
    v_colour = vec4(in_colour, in_alpha);
}
