#version 330
// Streak / analytic-droplet segments: one instance per segment, a 4-vertex strip covering
// the capsule of the disc's path (half-width = the largest projected drawn radius + 0.05 px).
#include "camera.glsl"

uniform float u_min_radius_px;
uniform float u_max_spread_alpha;

in vec3 in_start;
in vec3 in_end;
in float in_radius;
in float in_weight;
in float in_v0;
in float in_v1;
in int in_layer;

flat out vec2 v_p0;        // projected start [px]
flat out vec2 v_normal;    // unit normal of the image path, (s_y, -s_x)
flat out vec2 v_b0;        // (dP_xy - dz P_xy(0)/z(0)) / r: the motion relative to the ray to P(0)
flat out vec2 v_z;         // (z(0), dz) [m]
flat out float v_inv_r;    // 1 / drawn radius [1/m]
flat out float v_weight;   // w / k^2
flat out vec2 v_vrange;
flat out float v_layer;

void main() {
    vec2 p0 = project_px(in_start);
    vec2 p1 = project_px(in_end);
    float z_far = max(in_start.z, in_end.z);
    float z_near = min(in_start.z, in_end.z);
    // energy-preserving minimum size: r_eff = max(r_px, r_min), weight * (r_px / r_eff)^2
    float r_px_min = min(u_focal_px.x, u_focal_px.y) * in_radius / z_far;
    float s = max(1.0, u_min_radius_px / r_px_min);
    vec2 d = p1 - p0;
    float len = length(d);
    // a weighted (thinned) segment is spread wider until its peak per-pixel alpha is at most
    // u_max_spread_alpha or what weight 1 gives (compositor/gl/_prep.py spread_scale)
    float streak = len > 1e-6 ? 2.0 * r_px_min / len : 3.0e38;
    float target = max(u_max_spread_alpha, min(1.0 / (s * s), streak / s));
    float s_spread = min(sqrt(in_weight / target), len > 1e-6 ? in_weight * streak / target : 3.0e38);
    s = max(s, s_spread);
    float r_draw = in_radius * s;
    // pixel centres more than r from the path get no coverage; 0.05 px covers GL's vertex
    // snapping (1/256 px on llvmpipe and NVIDIA) so no covered centre falls outside
    float bound = max(u_focal_px.x, u_focal_px.y) * r_draw / z_near + 0.05;
    vec2 dir = len > 1e-6 ? d / len : vec2(1.0, 0.0);
    vec2 perp = vec2(-dir.y, dir.x);
    float along = (gl_VertexID & 1) == 0 ? -bound : len + bound;
    float across = (gl_VertexID & 2) == 0 ? -bound : bound;
    gl_Position = px_to_clip(p0 + dir * along + perp * across);
    vec3 delta = in_end - in_start;
    v_p0 = p0;
    v_normal = vec2(dir.y, -dir.x);
    v_b0 = (delta.xy - delta.z * in_start.xy / in_start.z) / r_draw;
    v_z = vec2(in_start.z, delta.z);
    v_inv_r = 1.0 / r_draw;
    v_weight = in_weight / (s * s);
    v_vrange = vec2(in_v0, in_v1);
    v_layer = float(in_layer);
}
