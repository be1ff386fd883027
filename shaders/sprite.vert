#version 330
// Droplet sprites: one instance per (droplet, sub-frame), a quad around the projected disc.
#include "camera.glsl"

uniform float u_min_radius_px;

in vec3 in_centre;
in float in_radius;
in float in_weight;

flat out vec2 v_centre_px;
flat out vec2 v_half_px;
flat out float v_z;
flat out float v_weight;

void main() {
    vec2 c = project_px(in_centre);
    vec2 r_px = u_focal_px * in_radius / in_centre.z;
    float s = max(1.0, u_min_radius_px / min(r_px.x, r_px.y));
    vec2 half_px = r_px * s;
    vec2 corner = vec2((gl_VertexID & 1) == 0 ? -1.0 : 1.0, (gl_VertexID & 2) == 0 ? -1.0 : 1.0);
    gl_Position = px_to_clip(c + corner * (half_px + 0.05));  // 0.05 px: see capsule.vert
    v_centre_px = c;
    v_half_px = half_px;
    v_z = in_centre.z;
    v_weight = in_weight / (s * s);
}
