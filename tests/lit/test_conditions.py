import pytest
import torch

from safemap_geo.lit.conditions import Condition, condition_inputs, expand_conditions, parse_condition

CAMS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]
CORR = ["fog", "snow"]
SEV = [1, 2, 3]


def test_parse_roundtrip():
    for text in ["full", "missing:CAM_BACK", "random:3", "corruption:fog:2"]:
        assert str(parse_condition(text, CAMS, CORR, SEV)) == text
    c = parse_condition("corruption:snow:3", CAMS, CORR, SEV)
    assert c.corruption == "snow" and c.severity == 3


@pytest.mark.parametrize(
    "text,match",
    [
        ("missing:FOO", "unknown camera 'FOO'"),
        ("random:6", r"k must lie in \[1, 5\]"),
        ("random:x", "integer"),
        ("corruption:rain:1", "unknown corruption"),
        ("corruption:fog:9", "unknown severity"),
        ("blur", "unknown condition"),
    ],
)
def test_parse_errors(text, match):
    with pytest.raises(ValueError, match=match):
        parse_condition(text, CAMS, CORR, SEV)


def test_expand_groups():
    conds = expand_conditions(["full", "missing"], CAMS)
    assert [str(c) for c in conds] == ["full"] + [f"missing:{c}" for c in CAMS]
    conds = expand_conditions(["full", "random", "corruption", "random:2"], CAMS, CORR, SEV)
    names = [str(c) for c in conds]
    assert names[:6] == ["full", "random:1", "random:2", "random:3", "random:4", "random:5"]
    assert names[6:] == [f"corruption:{c}:{s}" for c in CORR for s in SEV]
    with pytest.raises(ValueError, match="at least one"):
        expand_conditions([], CAMS)


def test_inputs_missing_and_random():
    images = torch.rand(3, 6, 3, 4, 5) + 0.1
    imgs, mask = condition_inputs(Condition("full"), images, CAMS, [0, 1, 2])
    assert mask.all() and torch.equal(imgs, images)
    imgs, mask = condition_inputs(parse_condition("missing:CAM_BACK", CAMS), images, CAMS, [0, 1, 2])
    assert (~mask[:, 3]).all() and mask[:, [0, 1, 2, 4, 5]].all()
    assert (imgs[:, 3] == 0).all() and torch.equal(imgs[:, 0], images[:, 0])
    cond = parse_condition("random:2", CAMS)
    _, m1 = condition_inputs(cond, images, CAMS, [10, 11, 12], seed=0)
    _, m2 = condition_inputs(cond, images[:1], CAMS, [10], seed=0)
    _, m3 = condition_inputs(cond, images, CAMS, [10, 11, 12], seed=1)
    assert ((~m1).sum(1) == 2).all()
    assert torch.equal(m1[0], m2[0])  # fixed per sample index, whatever the batch
    assert not torch.equal(m1, m3)


def test_inputs_shape_errors():
    with pytest.raises(ValueError, match="B, N, 3, H, W"):
        condition_inputs(Condition("full"), torch.rand(6, 3, 4, 5), CAMS, [0])
    with pytest.raises(ValueError, match="sample keys"):
        condition_inputs(Condition("full"), torch.rand(2, 6, 3, 4, 5), CAMS, [0])


def test_inputs_pass_the_corruption_options():
    g = torch.Generator().manual_seed(0)
    images = torch.rand(1, 6, 3, 24, 40, generator=g)
    cams = [f"C{i}" for i in range(6)]
    cond = parse_condition("corruption:motion_blur:hard", cams)
    at_size, _ = condition_inputs(cond, images, cams, [0])
    native, _ = condition_inputs(cond, images, cams, [0], corruption={"native_size": (900, 1600)})
    # the native trail is 20 px of a 1600-px-wide image: much milder on a 40-px-wide one
    assert (native - images).abs().mean() < 0.5 * (at_size - images).abs().mean()
    crash = parse_condition("corruption:camera_crash:hard", cams)
    _, code = condition_inputs(crash, images, cams, [0], seed=3)
    _, table = condition_inputs(crash, images, cams, [0], seed=3, corruption={"protocol": "mapbench_table"})
    assert int((~table).sum()) == 5 and int((~code).sum()) <= 5
    with pytest.raises(ValueError, match="valid protocols"):
        condition_inputs(crash, images, cams, [0], corruption={"protocol": "mapbench"})


def test_eval_corruption_options_default_to_the_rig_native_size():
    from omegaconf import OmegaConf

    from safemap_geo.lit.evaluation import corruption_options

    saved = OmegaConf.create({"rig": {"preset": "nuscenes", "image_size": [128, 352]}})
    ev = OmegaConf.create(
        {"corruption": {"protocol": "mapbench_table", "resolution": "native", "native_size": None}}
    )
    assert corruption_options(ev, saved) == {
        "protocol": "mapbench_table",
        "resolution": "native",
        "native_size": (900, 1600),
    }
    assert corruption_options(OmegaConf.create({}), saved)["protocol"] == "mapbench_code"
    with pytest.raises(ValueError, match="valid protocols"):
        corruption_options(OmegaConf.create({"corruption": {"protocol": "x"}}), saved)
