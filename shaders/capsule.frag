#version 330
// tau/T of a moving fronto-parallel disc at this pixel centre (see compositor/render/renderer.py):
// D(t) = P_xy(t) - z(t) d_q, the offset (in the drop's z-plane) between the drop centre and
// the pixel ray d_q = ((x - cx)/fx, (y - cy)/fy, 1), is linear in t, so the disc covers
// the pixel while |D(t)| <= r, a quadratic inequality in t.
#include "camera.glsl"
#include "fragment.glsl"

uniform vec2 u_inv_focal_px;  // (1/fx, 1/fy)
uniform sampler2DArray u_texture;  // (L, h, w) RGB, LINEAR, clamp-to-edge: v along (rows), u across

flat in vec2 v_p0;
flat in vec2 v_normal;
flat in vec2 v_b0;
flat in vec2 v_z;
flat in float v_inv_r;
flat in float v_weight;
flat in vec2 v_vrange;
flat in float v_layer;

out vec4 f_colour;

void main() {
    vec2 q = gl_FragCoord.xy;
    // d_q - P_xy(0)/z(0) from pixel differences (no cancellation of large numbers), so
    // D(t) / r = A + B t with A = -z(0) ddir / r and B = b0 - dz ddir / r
    vec2 ddir = (q - v_p0) * u_inv_focal_px;
    vec2 A = (-v_z.x * v_inv_r) * ddir;
    vec2 B = v_b0 - (v_z.y * v_inv_r) * ddir;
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
        // numerically stable roots of a t^2 + 2 b t + c
        float qq = b >= 0.0 ? -(b + sq) : sq - b;
        float inv_a = 1.0 / a;
        float r1 = qq * inv_a;
        float r2 = c / qq;
        cover = min(max(r1, r2), 1.0) - max(min(r1, r2), 0.0);
        if (cover <= 0.0) discard;
        tstar = clamp(-b * inv_a, 0.0, 1.0);
    }
    float z = v_z.x + tstar * v_z.y;
    if (occluded(z)) discard;
    // the disc centre at t* lies on the image path, so its offset across the path is
    // that of P(0): u = (q - p0) . n / r_px(t*)
    float u = clamp(dot(q - v_p0, v_normal) * z * v_inv_r * u_inv_focal_px.x, -1.0, 1.0);
    float v = mix(v_vrange.x, v_vrange.y, tstar);
    // hardware bilinear, clamp-to-edge (one filtered fetch is much cheaper than four
    // texelFetch on software GL; GPUs filter with 8-bit weights, see the test tolerances)
    vec3 radiance = texture(u_texture, vec3((u + 1.0) * 0.5, v, v_layer)).rgb;
    float k = cover * v_weight;
    f_colour = vec4(radiance * k, k);
}
