"""The router's Zenoh config (companion/peers/router.py), without opening it."""

import json

import pytest

from companion.peers.router import DEFAULT_LISTEN, RouterError, _endpoints, config


def test_router_mode_on_loopback_without_scouting_by_default():
    cfg = config()
    assert json.loads(cfg.get_json("mode")) == "router"
    assert _endpoints(cfg, "listen") == [DEFAULT_LISTEN] == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_a_config_files_endpoints_stand_unless_given_on_the_command_line(tmp_path):
    f = tmp_path / "r.json5"
    f.write_text('{listen: {endpoints: ["tcp/10.0.0.1:7447"]}, scouting: {multicast: {enabled: true}}, '
                 'transport: {auth: {usrpwd: {dictionary_file: "creds.txt"}}}}')
    cfg = config(config_file=f)
    assert _endpoints(cfg, "listen") == ["tcp/10.0.0.1:7447"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is True  # the file asked for it
    assert json.loads(cfg.get_json("transport/auth/usrpwd/dictionary_file")) == "creds.txt"
    cfg = config(["tcp/127.0.0.1:9000"], ["tcp/10.0.0.2:7447"], f)
    assert _endpoints(cfg, "listen") == ["tcp/127.0.0.1:9000"]
    assert _endpoints(cfg, "connect") == ["tcp/10.0.0.2:7447"]


@pytest.mark.parametrize("text,expected", [
    ("{bad", "r.json5: expected array, boolean, null, number, object, or string (line 1, column 1)"),
    ("{foo: 1}", "r.json5: unknown field `foo`"),
])
def test_a_bad_config_file_is_named_with_zenohs_reason_in_one_line(tmp_path, text, expected):
    f = tmp_path / "r.json5"
    f.write_text(text)
    with pytest.raises(RouterError) as err:
        config(config_file=f)
    assert expected in str(err.value) and "\n" not in str(err.value) and " at /" not in str(err.value)


def test_a_bad_endpoint_is_one_line():
    with pytest.raises(RouterError, match="bad endpoint in \\['7447'\\]: Endpoints must be of the form"):
        config(["7447"])
