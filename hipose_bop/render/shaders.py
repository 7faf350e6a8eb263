"""GLSL 4.1 core sources for the two programs of :mod:`hipose_bop.render`.

``geom`` writes only metric depth (camera Z in mm, float32) and integer ids (instance index,
``gl_PrimitiveID`` = face index within the object's single indexed draw call). ``shaded`` also writes a
lit colour (ambient + directional/point lights, Lambert + Blinn-Phong; vertex colours and/or a UV texture).
Depth is the perspective-correct interpolation of camera Z, not the linearised z-buffer, so its precision
is float32's (~1e-4 mm at 1 m) whatever near/far are.
"""

from __future__ import annotations

MAX_LIGHTS = 8

VERTEX = """
#version 410 core
layout(location = 0) in vec3 a_pos_mm;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec3 a_color;
layout(location = 3) in vec2 a_uv;
uniform mat4 u_model_view;
uniform mat4 u_proj;
out vec3 v_pos_cam;
out vec3 v_normal_cam;
out vec3 v_color;
out vec2 v_uv;
void main() {
    vec4 p = u_model_view * vec4(a_pos_mm, 1.0);
    v_pos_cam = p.xyz;
    v_normal_cam = mat3(u_model_view) * a_normal;
    v_color = a_color;
    v_uv = a_uv;
    gl_Position = u_proj * p;
}
"""

FRAGMENT_GEOM = """
#version 410 core
in vec3 v_pos_cam;
uniform int u_instance;
layout(location = 1) out float o_depth_mm;
layout(location = 2) out ivec2 o_ids;
void main() {
    o_depth_mm = v_pos_cam.z;
    o_ids = ivec2(u_instance, gl_PrimitiveID);
}
"""

FRAGMENT_SHADED = f"""
#version 410 core
#define MAX_LIGHTS {MAX_LIGHTS}
in vec3 v_pos_cam;
in vec3 v_normal_cam;
in vec3 v_color;
in vec2 v_uv;
uniform int u_instance;
uniform int u_shading;          // 0 smooth (vertex normals), 1 flat (face normals), 2 unlit
uniform int u_use_texture;
uniform sampler2D u_texture;
uniform vec3 u_ambient;         // colour * intensity
uniform int u_n_lights;
uniform vec4 u_light_pos[MAX_LIGHTS];   // w = 0: xyz = direction of travel; w = 1: xyz = position (mm)
uniform vec3 u_light_rgb[MAX_LIGHTS];   // colour * intensity
uniform float u_specular;
uniform float u_shininess;
layout(location = 0) out vec4 o_rgb;
layout(location = 1) out float o_depth_mm;
layout(location = 2) out ivec2 o_ids;
void main() {{
    o_depth_mm = v_pos_cam.z;
    o_ids = ivec2(u_instance, gl_PrimitiveID);
    vec3 base = v_color;
    if (u_use_texture != 0) {{
        base *= texture(u_texture, v_uv).rgb;
    }}
    if (u_shading == 2) {{
        o_rgb = vec4(base, 1.0);
        return;
    }}
    vec3 n = u_shading == 1 ? cross(dFdx(v_pos_cam), dFdy(v_pos_cam)) : v_normal_cam;
    n = length(n) > 0.0 ? normalize(n) : vec3(0.0, 0.0, -1.0);
    vec3 view = normalize(-v_pos_cam);
    if (dot(n, view) < 0.0) {{
        n = -n;   // two-sided lighting: BOP meshes have no consistent winding guarantee
    }}
    vec3 diffuse = vec3(0.0);
    vec3 spec = vec3(0.0);
    for (int i = 0; i < u_n_lights; ++i) {{
        vec3 l = u_light_pos[i].w == 0.0 ? -normalize(u_light_pos[i].xyz)
                                         : normalize(u_light_pos[i].xyz - v_pos_cam);
        float nl = max(dot(n, l), 0.0);
        diffuse += nl * u_light_rgb[i];
        if (nl > 0.0 && u_specular > 0.0) {{
            vec3 h = normalize(l + view);
            spec += u_specular * pow(max(dot(n, h), 0.0), u_shininess) * u_light_rgb[i];
        }}
    }}
    o_rgb = vec4(clamp(base * (u_ambient + diffuse) + spec, 0.0, 1.0), 1.0);
}}
"""
