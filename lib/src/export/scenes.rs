//! Scenes that render exported maps in other renderers, each the framing
//! of sssfactor's own renders: the sample as a W × H rectangle (one pixel
//! per light point, `pixel` scene units a side) at z = 0, seen straight
//! down by an orthographic camera of W × H pixels, lit by the built-in
//! spot scene's light: one sample width above the centre, an 11° cone. The maps are referred to by file name, beside the
//! scene, so a folder can be moved anywhere.
//!
//! - pbrt-v4: the `subsurface` material with `reflectance` and `mfp` image
//!   textures (pbrt converts them through its own diffusion tables);
//! - Mitsuba 3 (no BSSRDF plugin): a slab with an index-matched (`null`)
//!   boundary holding a `heterogeneous` medium whose `albedo` and `sigma_t` are grid volumes
//!   (`.vol`, written by [`vol`]) made from the maps, isotropic phase
//!   (similarity: σs = σs', σt = σa + σs'), rendered with `volpath`;
//! - Blender Cycles: a script for `blender -b -P scene.py` that builds the
//!   slab with a Principled BSDF (random walk) whose base colour is the
//!   reflectance and whose subsurface radius is the diffusion length.

/// What every scene needs to know of the sample.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    /// The light grid's width and height (the image's pixels).
    pub width: usize,
    pub height: usize,
    /// A pixel's side in scene units (`--pixel-size`).
    pub pixel: f64,
    /// The material's relative index of refraction.
    pub eta: f64,
}

impl Frame {
    fn half(&self) -> (f64, f64) {
        (
            self.width as f64 * self.pixel / 2.0,
            self.height as f64 * self.pixel / 2.0,
        )
    }

    /// Height of the camera and the light above the sample: one sample
    /// width, as the built-in spot scene's light.
    fn above(&self) -> f64 {
        self.width as f64 * self.pixel
    }

    /// The spot's cone half-angle and its soft edge (degrees): the
    /// built-in spot scene's (`sssfactor render --example`), lighting a
    /// disc of radius tan(11°) ≈ 0.19 sample widths.
    fn cone(&self) -> (f64, f64) {
        (11.0, 2.0)
    }
}

/// The pbrt-v4 scene (`pbrt scene.pbrt` writes pbrt.exr).
pub fn pbrt(f: &Frame) -> String {
    let (hx, hy) = f.half();
    let z = f.above();
    format!(
        "# written by sssfactor export: the sample's maps on a quad, seen straight down\n\
         LookAt 0 0 {z} 0 0 0 0 1 0\n\
         Camera \"orthographic\" \"float screenwindow\" [ {nx} {hx} {ny} {hy} ]\n\
         Film \"rgb\" \"integer xresolution\" [ {w} ] \"integer yresolution\" [ {h} ]\n    \
             \"string filename\" [ \"pbrt.exr\" ]\n\
         Sampler \"zsobol\" \"integer pixelsamples\" [ 256 ]\n\
         Integrator \"volpath\" \"integer maxdepth\" [ 64 ]\n\
         WorldBegin\n\
         LightSource \"spot\" \"point3 from\" [ 0 0 {z} ] \"point3 to\" [ 0 0 0 ]\n    \
             \"float coneangle\" [ {cone} ] \"float conedeltaangle\" [ {delta} ] \"rgb I\" [ 1 1 1 ]\n\
         Texture \"reflectance\" \"spectrum\" \"imagemap\" \"string filename\" [ \"albedo.exr\" ]\n\
         Texture \"mfp\" \"spectrum\" \"imagemap\" \"string filename\" [ \"mfp.exr\" ]\n\
         Material \"subsurface\" \"texture reflectance\" [ \"reflectance\" ] \"texture mfp\" [ \"mfp\" ]\n    \
             \"float eta\" [ {eta} ]\n\
         Shape \"bilinearmesh\" \"point3 P\" [ {nx} {ny} 0 {hx} {ny} 0 {nx} {hy} 0 {hx} {hy} 0 ]\n    \
             \"point2 uv\" [ 0 0 1 0 0 1 1 1 ]\n",
        nx = -hx,
        ny = -hy,
        w = f.width,
        h = f.height,
        cone = f.cone().0,
        delta = f.cone().1,
        eta = f.eta,
    )
}

/// The slab's thickness in pixels: deep enough that light leaving the
/// bottom is negligible for the mean free paths of the maps.
pub fn slab_depth(max_mfp_pixels: f64) -> f64 {
    (20.0 * max_mfp_pixels).max(4.0)
}

/// The Mitsuba 3 scene (`mitsuba scene.xml` writes scene.exr); `depth`
/// is the slab's thickness in pixels. The boundary is index-matched: a
/// smooth dielectric would hide the spot (a delta light) from every
/// next-event estimate inside, and the slab would render black.
pub fn mitsuba(f: &Frame, depth: f64) -> String {
    let (hx, hy) = f.half();
    let z = f.above();
    let d = depth * f.pixel;
    let grid = |name: &str, file: &str| {
        format!(
            "      <volume type=\"gridvolume\" name=\"{name}\">\n\
             \x20       <string name=\"filename\" value=\"{file}\"/>\n\
             \x20       <transform name=\"to_world\">\n\
             \x20         <scale x=\"{sx}\" y=\"{sy}\" z=\"{d}\"/>\n\
             \x20         <translate x=\"{nx}\" y=\"{ny}\" z=\"{nd}\"/>\n\
             \x20       </transform>\n\
             \x20     </volume>\n",
            sx = 2.0 * hx,
            sy = 2.0 * hy,
            nx = -hx,
            ny = -hy,
            nd = -d,
        )
    };
    format!(
        "<!-- written by sssfactor export: an index-matched slab holding the maps as a heterogeneous medium -->\n\
         <scene version=\"3.0.0\">\n\
         \x20 <integrator type=\"volpath\">\n\
         \x20   <integer name=\"max_depth\" value=\"-1\"/>\n\
         \x20 </integrator>\n\
         \x20 <sensor type=\"orthographic\">\n\
         \x20   <transform name=\"to_world\">\n\
         \x20     <scale x=\"{hx}\" y=\"{hy}\"/>\n\
         \x20     <lookat origin=\"0, 0, {z}\" target=\"0, 0, 0\" up=\"0, 1, 0\"/>\n\
         \x20   </transform>\n\
         \x20   <sampler type=\"independent\">\n\
         \x20     <integer name=\"sample_count\" value=\"256\"/>\n\
         \x20   </sampler>\n\
         \x20   <film type=\"hdrfilm\">\n\
         \x20     <integer name=\"width\" value=\"{w}\"/>\n\
         \x20     <integer name=\"height\" value=\"{h}\"/>\n\
         \x20     <rfilter type=\"box\"/>\n\
         \x20   </film>\n\
         \x20 </sensor>\n\
         \x20 <emitter type=\"spot\">\n\
         \x20   <transform name=\"to_world\">\n\
         \x20     <lookat origin=\"0, 0, {z}\" target=\"0, 0, 0\" up=\"0, 1, 0\"/>\n\
         \x20   </transform>\n\
         \x20   <rgb name=\"intensity\" value=\"1, 1, 1\"/>\n\
         \x20   <float name=\"cutoff_angle\" value=\"{cone}\"/>\n\
         \x20   <float name=\"beam_width\" value=\"{beam}\"/>\n\
         \x20 </emitter>\n\
         \x20 <shape type=\"cube\">\n\
         \x20   <transform name=\"to_world\">\n\
         \x20     <scale x=\"{hx}\" y=\"{hy}\" z=\"{hd}\"/>\n\
         \x20     <translate z=\"{nhd}\"/>\n\
         \x20   </transform>\n\
         \x20   <bsdf type=\"null\"/>\n\
         \x20   <medium type=\"heterogeneous\" name=\"interior\">\n\
         \x20     <phase type=\"isotropic\"/>\n\
         {albedo}{sigma_t}\
         \x20     <float name=\"scale\" value=\"1\"/>\n\
         \x20   </medium>\n\
         \x20 </shape>\n\
         </scene>\n",
        w = f.width,
        h = f.height,
        cone = f.cone().0,
        beam = f.cone().0 - f.cone().1,
        hd = d / 2.0,
        nhd = -d / 2.0,
        albedo = grid("albedo", "albedo.vol"),
        sigma_t = grid("sigma_t", "sigma_t.vol"),
    )
}

/// A Mitsuba grid volume (`.vol`, version 3, float32): `values` of
/// `channels` per voxel over width × height × depth voxels, x fastest,
/// spanning the unit cube (the scene's transform places it).
pub fn vol(
    values: &[f32],
    (width, height, depth): (usize, usize, usize),
    channels: usize,
) -> Vec<u8> {
    let mut out = Vec::with_capacity(48 + values.len() * 4);
    out.extend_from_slice(b"VOL");
    out.push(3);
    for v in [
        1i32,
        width as i32,
        height as i32,
        depth as i32,
        channels as i32,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for b in [0f32, 0.0, 0.0, 1.0, 1.0, 1.0] {
        out.extend_from_slice(&b.to_le_bytes());
    }
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The Blender script: `blender -b -P scene.py` builds the scene beside
/// the maps and renders cycles.exr with Cycles.
pub fn blender(f: &Frame, depth: f64) -> String {
    let (hx, hy) = f.half();
    format!(
        r#""""Written by sssfactor export. Run: blender -b -P scene.py
Builds the sample as a slab with a Principled BSDF (random-walk subsurface
scattering; base colour: albedo.exr, subsurface radius:
diffusion_length.exr), an
orthographic camera straight above it and a spot light, and renders
cycles.exr (linear float) beside this file with Cycles."""
import os

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
WIDTH, HEIGHT, PIXEL = {w}, {h}, {pixel}
ABOVE = {above}

bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.engine = "CYCLES"
scene.cycles.samples = 256
# no denoiser: the render is a measurement (and some builds have none)
scene.cycles.use_denoising = False
# every light sample counts (the default threshold drops faint ones)
scene.cycles.light_sampling_threshold = 0.0
scene.view_settings.view_transform = "Standard"
scene.render.resolution_x, scene.render.resolution_y = WIDTH, HEIGHT
scene.render.resolution_percentage = 100
scene.render.image_settings.file_format = "OPEN_EXR"
scene.render.image_settings.color_depth = "32"
scene.render.filepath = os.path.join(HERE, "cycles.exr")

# a closed slab, its top face at z = 0 (a random walk needs an inside)
bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, -{depth} / 2.0))
plane = bpy.context.active_object
plane.scale = ({sx}, {sy}, {depth})

material = bpy.data.materials.new("sssfactor")
material.use_nodes = True
nodes, links = material.node_tree.nodes, material.node_tree.links
bsdf = nodes["Principled BSDF"]
inputs = bsdf.inputs


# the maps span the slab's top face: generated coordinates run 0..1 over
# its bounding box (a cube's own UVs would show a piece of each map)
coords = nodes.new("ShaderNodeTexCoord")


def image(name):
    node = nodes.new("ShaderNodeTexImage")
    node.image = bpy.data.images.load(os.path.join(HERE, name))
    node.image.colorspace_settings.is_data = True  # linear values, as written
    node.interpolation = "Closest"
    links.new(coords.outputs["Generated"], node.inputs["Vector"])
    return node


albedo = image("albedo.exr")
links.new(albedo.outputs["Color"], inputs["Base Color"])
# Blender 3 takes the subsurface colour from its own input
if "Subsurface Color" in inputs:
    links.new(albedo.outputs["Color"], inputs["Subsurface Color"])
# Cycles' radius is how far light spreads: the diffusion length
links.new(image("diffusion_length.exr").outputs["Color"], inputs["Subsurface Radius"])
# Blender 4 names the weight "Subsurface Weight"; Blender 3, "Subsurface"
inputs["Subsurface Weight" if "Subsurface Weight" in inputs else "Subsurface"].default_value = 1.0
# the map is in scene units already (--pixel-size units)
if "Subsurface Scale" in inputs:
    inputs["Subsurface Scale"].default_value = 1.0
if "Subsurface IOR" in inputs:
    inputs["Subsurface IOR"].default_value = {eta}
bsdf.subsurface_method = "RANDOM_WALK"
plane.data.materials.append(material)

camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
camera.data.type = "ORTHO"
camera.data.ortho_scale = max(WIDTH, HEIGHT) * PIXEL
camera.location = (0.0, 0.0, ABOVE)
scene.collection.objects.link(camera)
scene.camera = camera

light = bpy.data.objects.new("spot", bpy.data.lights.new("spot", "SPOT"))
light.data.spot_size = {cone_rad}
light.data.spot_blend = {blend}
light.data.energy = 1000.0
light.location = (0.0, 0.0, ABOVE)
scene.collection.objects.link(light)

bpy.ops.render.render(write_still=True)
"#,
        w = f.width,
        h = f.height,
        pixel = f.pixel,
        above = f.above(),
        sx = 2.0 * hx,
        sy = 2.0 * hy,
        eta = f.eta,
        depth = depth * f.pixel,
        cone_rad = 2.0 * f.cone().0.to_radians(),
        blend = f.cone().1 / f.cone().0,
    )
}
