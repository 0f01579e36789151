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
