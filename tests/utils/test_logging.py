import logging

from safemap_geo.utils.logging import get_logger, is_rank_zero


def test_logger_is_under_package_and_rank_filtered(monkeypatch, caplog):
    log = get_logger("lit.test")
    assert log.name == "safemap_geo.lit.test"
    monkeypatch.setenv("RANK", "1")
    assert not is_rank_zero()
    with caplog.at_level(logging.INFO, logger="safemap_geo"):
        log.info("hidden on rank 1")
        log.warning("warnings always")
    assert "hidden on rank 1" not in caplog.text
    assert "warnings always" in caplog.text
    monkeypatch.setenv("RANK", "0")
    with caplog.at_level(logging.INFO, logger="safemap_geo"):
        log.info("shown on rank 0")
    assert "shown on rank 0" in caplog.text


def test_lightning_chatter_and_known_warnings_are_held_back_unless_verbose(caplog):
    import warnings

    from safemap_geo.utils.logging import quiet_library_output

    rank_zero = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    root = logging.getLogger()
    level = root.level
    try:
        root.setLevel(logging.INFO)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            quiet_library_output()
            quiet_library_output()  # once is enough: no second filter
            warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated, use", FutureWarning, stacklevel=1)
            warnings.warn("a warning of the run's own", UserWarning, stacklevel=1)
        assert [str(w.message) for w in caught] == ["a warning of the run's own"]
        assert sum(type(f).__name__ == "_ChatterFilter" for f in rank_zero.filters) == 1
        with caplog.at_level(logging.INFO, logger="lightning.pytorch.utilities.rank_zero"):
            rank_zero.info("💡 Tip: For seamless cloud logging, try installing a product")
            rank_zero.info("GPU available: False, used: False")
        assert "Tip" not in caplog.text and "GPU available" in caplog.text
        root.setLevel(logging.DEBUG)  # hydra.verbose=true
        with caplog.at_level(logging.DEBUG, logger="lightning.pytorch.utilities.rank_zero"):
            rank_zero.info("💡 Tip: shown when verbose")
        assert "shown when verbose" in caplog.text
    finally:
        root.setLevel(level)


def test_the_model_summary_has_no_flops_column():
    from safemap_geo.lit.summary import summary_table

    data = [
        (" ", ["0", "1"]),
        ("Name", ["model", "criterion"]),
        ("Type", ["MapTRLite", "MapCriterion"]),
        ("Params", ["69.3 K", "0"]),
        ("Mode", ["train", "train"]),
        ("FLOPs", ["0", "0"]),
    ]
    text = summary_table(data, 69_312, 69_312, 0.277)
    lines = text.splitlines()
    assert lines[0].split() == ["Name", "Type", "Params", "Mode"] and "FLOPs" not in text
    assert lines[1].split() == ["model", "MapTRLite", "69.3", "K", "train"]
    assert lines[-1] == "total params: 69.3 K (0.277 MB)" and "non-trainable params: 0" in text
