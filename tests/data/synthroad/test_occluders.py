import numpy as np

from safemap_geo.data.synthroad.occluders import clip_near, draw_faces, scene_faces
from safemap_geo.data.synthroad.scene import Prism, Scene, Wall, generate_scene
from safemap_geo.geometry import CameraRig


def _camera():
    rig = CameraRig.from_yaws(["F"], [0.0], (60, 80), hfov_deg=90.0, height=1.5)
    return rig.intrinsics[0].numpy(), rig.cam_T_ego[0].numpy()


def _scene(objects):
    base = generate_scene(0)
    return Scene(
        base.roads,
        base.road_area,
        0.0,
        0.3,
        [],
        [],
        [],
        vehicles=[o for o in objects if isinstance(o, Prism)],
        facades=[o for o in objects if isinstance(o, Wall)],
        appearance=base.appearance,
    )


def _box(x, y, size=1.0, colour=(250, 0, 0)):
    fp = np.array([[x - size, y - size], [x + size, y - size], [x + size, y + size], [x - size, y + size]])
    return Prism(fp, 0.0, 3.0, colour)


def test_clip_near():
    quad = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 0.0, 2.0], [0.0, 0.0, 2.0]])
    out = clip_near(quad, 0.5)
    assert len(out) == 4 and (out[:, 2] >= 0.5 - 1e-12).all()
    assert len(clip_near(quad - np.array([0, 0, 5.0]), 0.5)) == 0


def test_box_in_front_is_drawn_and_box_behind_is_not():
    K, T = _camera()
    img = np.zeros((60, 80, 3), np.uint8)
    draw_faces(img, scene_faces(_scene([_box(8.0, 0.0)])), K, T)
    assert img[30, 40, 0] > 100 and img[30, 40, 1] == 0 and img[0, 0].sum() == 0
    img2 = np.zeros((60, 80, 3), np.uint8)
    draw_faces(img2, scene_faces(_scene([_box(-8.0, 0.0)])), K, T)
    assert img2.sum() == 0


def test_painters_order_near_box_hides_far_box():
    K, T = _camera()
    img = np.zeros((60, 80, 3), np.uint8)
    near, far = _box(6.0, 0.0, colour=(0, 250, 0)), _box(14.0, 0.0, colour=(250, 0, 0))
    draw_faces(img, scene_faces(_scene([near, far])), K, T)
    assert img[30, 40, 1] > 100 and img[30, 40, 0] == 0


def test_face_straddling_the_near_plane_is_clipped_not_garbage():
    K, T = _camera()
    img = np.zeros((60, 80, 3), np.uint8)
    side = Prism(np.array([[-5.0, 1.5], [10.0, 1.5], [10.0, 3.5], [-5.0, 3.5]]), 0.0, 3.0, (250, 0, 0))
    draw_faces(img, scene_faces(_scene([side])), K, T)  # a long box beside the camera, reaching behind it
    drawn = img.sum(-1) > 0
    assert drawn[:, :10].mean() > 0.5  # its near face fills the left edge of the image
    assert not drawn[:, 45:].any()  # and nothing spills to the right


def test_wall_is_two_sided():
    K, T = _camera()
    for pts in (np.array([[10.0, -5.0], [10.0, 5.0]]), np.array([[10.0, 5.0], [10.0, -5.0]])):
        img = np.zeros((60, 80, 3), np.uint8)
        draw_faces(img, scene_faces(_scene([Wall(pts, 6.0, (200, 200, 200))])), K, T)
        assert img[25, 40].sum() > 0
