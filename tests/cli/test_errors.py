import pytest
from hydra.errors import InstantiationException

from safemap_geo.cli.errors import user_error_message, user_errors


def test_user_error_message_finds_the_wrapped_value_error():
    try:
        try:
            raise ValueError("data.batch_size must be\n positive")
        except ValueError as e:
            raise InstantiationException("Error in call to target") from e
    except InstantiationException as wrapped:
        assert user_error_message(wrapped) == "data.batch_size must be positive"
    assert user_error_message(RuntimeError("a bug")) is None


def test_user_errors_exit_2_with_one_line(capsys, monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as info, user_errors("prog"):
        raise ValueError("bad value")
    assert info.value.code == 2
    assert capsys.readouterr().err == "prog: error: bad value\n"
    with pytest.raises(RuntimeError), user_errors():  # not a user error: the traceback stays
        raise RuntimeError("a bug")
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(ValueError), user_errors():
        raise ValueError("bad value")
