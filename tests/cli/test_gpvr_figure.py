from safemap_geo.cli import gpvr_figure
from safemap_geo.lit.gpvr_figure import reference_point_figure


def test_figure_has_both_samplers_for_a_missing_front_camera(tmp_path):
    out = tmp_path / "points.png"
    assert gpvr_figure.main(["--missing", "CAM_FRONT", "--out", str(out), "--image-size", "64", "176"]) == 0
    assert out.stat().st_size > 5000
    fig = reference_point_figure("CAM_BACK", image_size=(64, 176))
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels[0].startswith("image") and labels[1].startswith("ray")
