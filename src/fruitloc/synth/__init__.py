"""Synthetic stereo orchard with exact ground truth.

An analytic scene (spherical apples with calyx basin, stem cavity, lenticels and streaks;
elliptic leaves; capsule branches; a far background) is ray-cast from both cameras of a
:class:`~fruitloc.camera.StereoRig`, through the lens distortion when the rig has any, under
``day``, ``overcast`` or ``night`` (flash) light, with sensor noise.

>>> scene = sample_stereo_scene(0, image_wh=(320, 240), n_apples=3)
>>> render = render_stereo(scene, 0)          # doctest: +SKIP
>>> write_scene(render, scene, "out/scene_0000")   # doctest: +SKIP

Scene folder layout (``write_scene``; ``synth_stereo`` writes ``scene_0000``, ...)::

    left.png, right.png              BGR uint8 images (as cv2.imwrite writes them)
    rig.yaml                         StereoRig.save (K1, D1, K2, D2, R, T; T in metres)
    truth.json                       scene and per-apple truth (below)
    left_visible.png, right_visible.png
                                     uint16 label maps: 0 = no apple, i + 1 = apple id i (visible)
    left_calyx.png, right_calyx.png  uint16 label maps: 0 = no calyx, i + 1 = apple id i's visible
                                     calyx basin (surface within 0.38 rad of its calyx axis)
    left_amodal/ID.png, right_amodal/ID.png
                                     uint8 0/255, apple ID's silhouette with no occluder, clipped
                                     to the image; one file per apple that projects into the view
    left_depth.png                   uint16, depth Z of the left view's first surface (apple,
                                     leaf, branch), 0.1 mm units, 0 = none (sky, ground): the
                                     truth of a disparity map (fruitloc.evaluation.disparity_errors)

``truth.json`` (``schema_version`` 1): ``seed`` (the int the scene was sampled from; null for a
Generator), ``image_wh``, ``lighting``, ``rig_rectified``, ``n_leaves``, ``n_branches`` and
``apples``, a list with ids 0..N-1, each with ``center_m`` [x, y, z] and ``calyx_axis`` (unit,
centre toward the calyx) in the physical left camera's optical frame (x right, y down,
z forward, metres), ``radius_m``, ``visible_fraction`` {"left", "right"} = visible pixels /
pixels of the whole apple's image, including what the image border cuts off (0 for an apple
outside a view; ``in_frame_fraction_<view>`` is the share inside the image), ``occlusion`` {"left", "right"} and
``occlusion_class`` (the worse view) in paper 002's classes ``slight`` (< 30 % hidden),
``moderate`` (30-60 %), ``severe`` (60-90 %), ``complete`` (> 90 %), ``box_left``/``box_right``
(tight visible box ``[x1, y1, x2, y2]``, pixel edges: columns c0..c1 give x1 = c0, x2 = c1 + 1;
null if invisible), ``amodal_box_left``/``amodal_box_right`` and the pixel counts
``visible_pixels_<view>``, ``amodal_pixels_<view>``, and the calyx basin's visibility in each
view, ``calyx_visibility`` {"left", "right"} ("full", "partial", "none", as the RGB-D frames'
definition) with ``calyx_rim_visible_fraction`` and ``calyx_area_visible_fraction`` {"left",
"right"} (lens distortion is left out of their in-image test). Scenes written by ``synth_stereo`` also
carry ``batch`` {"seed", "index"}: scene ``index`` of a batch is sampled from
``scene_seed(seed, index)`` (that is its ``seed``) and renders the same whatever the count.

RGB-D frames (:func:`render_rgbd`, ``fruitloc synth rgbd``; :mod:`._rgbd`): the scene's left
camera as a colour camera with an aligned depth image, the apples carved with a real calyx
basin and stalk cavity, the depth through a D4xx-like error model (:class:`DepthModel`). Frame
folder: ``color.png``, ``depth.png`` (uint16 mm), ``intrinsics.yaml``, ``truth.json`` (per
apple ``center_m``, ``radius_m``, ``pose_axis``, ``calyx_visibility``, ``visible_fraction``),
``apple_visible.png``, ``calyx_visible.png``.

Limits (stereo): apples are exact spheres (the calyx basin and stem cavity are shading and bent
normals, not geometry, so ``center_m`` is exact); no cast shadows; leaves are flat ellipses.
"""

from fruitloc.synth._folder import LoadedScene, load_scene, scene_seed, synth_stereo, write_scene
from fruitloc.synth._handeye import synth_handeye
from fruitloc.synth._render import StereoRender, pixel_rays, render_stereo
from fruitloc.synth._rgbd import (D435, D457, DepthModel, RgbdRender, load_rgbd_frame,
                                  render_rgbd, sample_rgbd_scene, synth_rgbd, write_rgbd_frame)
from fruitloc.synth._sequence import moved_scene, synth_sequence
from fruitloc.synth._scene import (
                                   Apple,
                                   Branch,
                                   CameraEffects,
                                   Leaf,
                                   Lighting,
                                   StereoScene,
                                   Variety,
                                   sample_stereo_scene,
)
from fruitloc.synth._truth import OCCLUSION_CLASSES, SCHEMA_VERSION, occlusion_class

__all__ = [
    "moved_scene", "synth_handeye", "synth_sequence",
    "D435", "D457", "DepthModel", "RgbdRender", "load_rgbd_frame", "render_rgbd",
    "sample_rgbd_scene", "synth_rgbd", "write_rgbd_frame",
    "OCCLUSION_CLASSES", "SCHEMA_VERSION", "Apple", "Branch", "CameraEffects", "Leaf", "Lighting", "LoadedScene",
    "StereoRender", "StereoScene", "load_scene", "occlusion_class", "pixel_rays",
    "render_stereo", "sample_stereo_scene", "scene_seed", "synth_stereo", "Variety", "write_scene",
]
