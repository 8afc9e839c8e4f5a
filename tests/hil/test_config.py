import pytest

from hil.config import ConfigError, load_toml, with_overrides
from teleop.scenario import Scenario


def write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_full_config_round_trip(tmp_path):
    p = write(
        tmp_path,
        """
delay_ms = 500
operator = { kind = "sine", amplitude_n = 4.0, frequency_hz = 0.5 }
[master.reaching]
epsilon = 0.8
fast = true
[slave]
beta = 8
[slave.damping_bounds]
min = 1.0
max = 2.0
""",
    )
    sc = load_toml(Scenario, p)
    assert sc.delay_ms == 500.0 and sc.master.reaching.epsilon == 0.8 and sc.master.reaching.fast
    assert sc.slave.beta == 8.0 and sc.slave.damping_bounds.max == 2.0 and sc.operator["kind"] == "sine"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("delay = 3", "delay: unknown key"),
        ("delay_ms = 'abc'", "delay_ms: expected a number"),
        ("delay_ms = -5", "delay_ms: must be >= 0"),
        ("[slave]\ngamma = 2.5", r"slave\.gamma"),
        ("[master.mass_bounds]\nmin = 1.0\nmax = 0.5", r"master\.mass_bounds: min 1.0 > max 0.5"),
        ("[master.reaching]\nepsilon = 0", "boundary layer must be > 0"),
        ("[slave.reaching]\nrho = 0.3", r"slave\.reaching\.rho"),
        ("master = 3", "master: expected a table"),
        ("paper = 1", "paper: expected true or false"),
        ("operator = { kind = 'zigzag' }", "unknown profile"),
        ("delay_ms = = 3", "not valid TOML"),
    ],
)
def test_bad_config_names_the_key(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_toml(Scenario, write(tmp_path, text))


def test_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_toml(Scenario, tmp_path / "missing.toml")


def test_overrides_by_dotted_path():
    sc = with_overrides(Scenario(), {"slave.reaching.epsilon": 0.3, "delay_ms": 10.0})
    assert sc.slave.reaching.epsilon == 0.3 and sc.delay_ms == 10.0
    with pytest.raises(ConfigError, match="unknown key"):
        with_overrides(Scenario(), {"slave.nope": 1.0})


def test_toml_writer_round_trips(tmp_path):
    from hil.config import to_toml

    sc = with_overrides(Scenario(), {"slave.reaching.epsilon": 0.3, "operator": {"kind": "sine", "offset_n": 1.0}})
    p = tmp_path / "s.toml"
    p.write_text(to_toml(sc))
    assert load_toml(Scenario, p) == sc
