# Synthetic scenes: layout, camera and sensor (symlit.synth.scene.SceneConfig).
_target_: symlit.synth.scene.SceneConfig
_convert_: all
width: 640
height: 480
objects_per_scene: [3, 6]    # inclusive
spread: 0.18                 # m: objects dropped within this radius, footprints never overlap
distance: [0.5, 1.2]         # m: camera to look-at point
elevation_deg: [8.0, 55.0]   # camera elevation above the table
target_jitter: 0.1           # m: look-at point around the objects (objects may leave the view)
table_size: 1.2              # m
render_spacing: 0.002        # m: surfel spacing of procedural shapes
noise: true                  # sensor-like depth and colour degradation
depth_noise: 0.0015          # m at 1 m depth, grows with depth squared
edge_threshold: 0.02         # m: depth jump that marks an edge
edge_dropout: 0.7            # probability an edge pixel loses its depth
color_noise: 3.0             # 8-bit levels
depth_smoothing: 0.0         # px: bilateral smoothing of the depth, edges kept (0: none)
depth_quantum: 0.0           # m: readings rounded to this (0: only the PNG's unit)
random_colors: false         # true: each object's base colour drawn per scene, not its class's
texture_amplitude: 0.0       # 8-bit levels: smooth random surface texture (0: flat colours)
texture_wavelength: [0.01, 0.1]  # m: the texture's wavelengths
depth_factor: 10000          # depth PNG units per metre (YCB-Video's)
# Textured meshes only (data.meshes_root; the surfels keep one fixed light):
light_intensity: [0.5, 1.2]      # the directional light's strength
ambient: [0.2, 0.5]               # the ambient light's
specular: [0.0, 0.4]             # the highlight's
exposure: [0.8, 1.25]            # the camera's gain
light_color_jitter: 0.06         # std of the light's colour about white
white_balance_jitter: 0.05       # std of the camera's channel gains about 1
floor_drop: 0.75                 # m: the floor beyond the table lies this far below it
label_translation: 0.0015        # m: labels drawn from poses this far off (std per axis),
label_rotation_deg: 0.75         # and turned by this (std): real labels come from annotated poses
color_blur: 0.6                  # px: std of the optics' blur of the colour
saturation: [1.1, 1.7]           # the camera's colour saturation gain
grazing_cosine: 0.3              # 80 % of pixels seen at a cosine below this lose their depth,
dark_albedo: 0.08                # and of pixels whose grey albedo is below this
projector_baseline: 0            # m: the depth projector's offset along x, its shadows without depth (0.075 like the real
                                 # sensor's cost experiment=ycb's network alone 0.35 below 60 % on the real frames: off)
