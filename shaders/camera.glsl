// Pinhole camera shared by every pass (compositor/scene/camera.py).
// Pixel (col, row) covers [col, col+1) x [row, row+1); image row 0 is the top row and is
// also framebuffer row 0 (NDC y = 2 y / H - 1, no flip), so gl_FragCoord.xy is the pixel
// centre (col + 0.5, row + 0.5) in image coordinates and read-back needs no flip.
uniform vec2 u_focal_px;   // (fx, fy)
uniform vec2 u_centre_px;  // (cx, cy)
uniform vec2 u_size_px;    // (W, H)

vec2 project_px(vec3 p_cam_m) {
    return u_focal_px * p_cam_m.xy / p_cam_m.z + u_centre_px;
}

vec4 px_to_clip(vec2 px) {
    return vec4(2.0 * px / u_size_px - 1.0, 0.0, 1.0);
}
