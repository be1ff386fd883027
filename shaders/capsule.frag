#version 330
// tau/T of a moving fronto-parallel disc at this pixel centre (see compositor/render/renderer.py):
// D(t) = P_xy(t) - z(t) d_q, the offset (in the drop's z-plane) between the drop centre and
// the pixel ray d_q = ((x - cx)/fx, (y - cy)/fy, 1), is linear in t, so the disc covers
// the pixel while |D(t)| <= r, a quadratic inequality in t.
#include "camera.glsl"
#include "fragment.glsl"

uniform sampler2DArray u_texture;  // (L, h, w) RGB: v along (rows), u across (columns)

flat in vec3 v_start;
flat in vec3 v_delta;
flat in vec2 v_p0;
flat in vec2 v_dir;
flat in float v_radius_m;
flat in float v_weight;
flat in vec2 v_vrange;
flat in int v_layer;

out vec4 f_colour;

void main() {
    vec2 q = gl_FragCoord.xy;
    // d_q - P_xy(0)/z(0), from pixel differences (no cancellation of large numbers)
    vec2 ddir = (q - v_p0) / u_focal_px;
    vec2 dir0 = (v_p0 - u_centre_px) / u_focal_px;
    float inv_r = 1.0 / v_radius_m;
    vec2 A = -v_start.z * ddir * inv_r;
    vec2 B = (v_delta.xy - v_delta.z * (dir0 + ddir)) * inv_r;
    float a = dot(B, B);
    float b = dot(A, B);
    float c = dot(A, A) - 1.0;
    float cover;
    float tstar;
    if (a < 1.0e-8) {
        if (c > 0.0) discard;
        cover = 1.0;
        tstar = 0.5;
    } else {
        float disc = b * b - a * c;
        if (disc <= 0.0) discard;
        float sq = sqrt(disc);
        float t1;
        float t2;
        if (b >= 0.0) {
            float qq = -(b + sq);
            t1 = qq / a;
            t2 = c / qq;
        } else {
            float qq = sq - b;
            t2 = qq / a;
            t1 = c / qq;
        }
        cover = min(t2, 1.0) - max(t1, 0.0);
        if (cover <= 0.0) discard;
        tstar = clamp(-b / a, 0.0, 1.0);
    }
    vec3 p = v_start + tstar * v_delta;
    if (occluded(p.z)) discard;
    vec2 c_px = project_px(p);
    float r_px = u_focal_px.x * v_radius_m / p.z;
    vec2 n = vec2(v_dir.y, -v_dir.x);
    float u = clamp(dot(q - c_px, n) / r_px, -1.0, 1.0);
    float v = mix(v_vrange.x, v_vrange.y, tstar);
    ivec2 size = textureSize(u_texture, 0).xy;
    vec3 radiance = bilinear_array(u_texture, v_layer,
                                   vec2((u + 1.0) * 0.5 * float(size.x), v * float(size.y))).rgb;
    float k = cover * v_weight;
    f_colour = vec4(radiance * k, k);
}
