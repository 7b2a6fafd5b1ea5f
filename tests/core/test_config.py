import argparse
import dataclasses

import pytest

from jaxthesis.core import config as config_lib
from jaxthesis.core.config import ConfigError, param


@dataclasses.dataclass(frozen=True)
class Toy:
    name: str = param("a", "a name", choices=("a", "b"))
    rate: float = param(0.5, "a rate", low=0, high=1, low_inclusive=False)
    sizes: tuple[int, ...] = param((1, 2), "sizes", low=1, unique=True)
    flag: bool = param(False, "a flag")
    pair: tuple[int, ...] | None = param(None, "optional pair")
    clip: float | None = param(1.0, "a clip; None: off", low=0, low_inclusive=False)

    def check(self):
        if self.pair is not None and len(self.pair) != 2:
            raise ConfigError("pair: expected two numbers")


def test_defaults_are_valid():
    assert config_lib.validate(Toy()) == Toy()


@pytest.mark.parametrize("change, field, words", [
    ({"name": "c"}, "name", "one of 'a', 'b'"),
    ({"rate": 0.0}, "rate", "> 0"),
    ({"rate": 1.5}, "rate", "<= 1"),
    ({"rate": float("nan")}, "rate", "not a valid float"),
    ({"sizes": (1, 0)}, "sizes", ">= 1"),
    ({"sizes": ()}, "sizes", "non-empty list"),
    ({"flag": 1}, "flag", "not a valid bool"),
    ({"pair": (1, 2, 3)}, "pair", "two numbers"),
    ({"sizes": (1, 2, 1)}, "sizes", "1 is listed twice"),
])
def test_bad_values_name_the_field(change, field, words):
    with pytest.raises(ConfigError) as err:
        config_lib.validate(dataclasses.replace(Toy(), **change))
    assert str(err.value).startswith(f"{field}:")
    assert words in str(err.value)


def test_a_value_may_repeat_where_the_list_is_not_a_sweep_axis():
    assert config_lib.validate(dataclasses.replace(Toy(), pair=(3, 3))).pair == (3, 3)


def test_command_line_round_trip():
    parser = argparse.ArgumentParser()
    config_lib.add_arguments(parser, Toy)
    args = parser.parse_args(["--name", "b", "--sizes", "3", "4", "--flag", "--rate", "0.25"])
    cfg = config_lib.from_args(Toy, args)
    assert cfg == Toy(name="b", rate=0.25, sizes=(3, 4), flag=True)
    assert config_lib.from_dict(Toy, config_lib.to_dict(cfg)) == cfg
    help_text = parser.format_help()
    assert "a rate (default: 0.5; > 0 and <= 1)" in " ".join(help_text.split())


@pytest.mark.parametrize("config", [
    Toy(), Toy(name="b", rate=0.125, sizes=(3,), flag=True, pair=(4, 5), clip=None),
    dataclasses.replace(Toy(flag=True), flag=False)])
def test_to_args_gives_the_options_that_read_back_as_the_config(config):
    parser = argparse.ArgumentParser()
    config_lib.add_arguments(parser, Toy)
    assert config_lib.from_args(Toy, parser.parse_args(config_lib.to_args(config))) == config
    assert config_lib.to_args(Toy(clip=None, flag=True)) == ["--flag", "--clip", "none"]


def test_an_optional_option_with_a_set_default_can_be_turned_off():
    parser = argparse.ArgumentParser()
    config_lib.add_arguments(parser, Toy)
    assert config_lib.from_args(Toy, parser.parse_args([])).clip == 1.0
    assert config_lib.from_args(Toy, parser.parse_args(["--clip", "none"])).clip is None
    assert config_lib.from_args(Toy, parser.parse_args(["--clip", "0.5"])).clip == 0.5
    with pytest.raises(ConfigError, match="^clip: -1.0 is out of range"):
        config_lib.from_args(Toy, parser.parse_args(["--clip", "-1"]))
    with pytest.raises(SystemExit):
        parser.parse_args(["--clip", "off"])  # argparse: invalid float value: 'off'
    assert "(default: 1.0; > 0; or none)" in " ".join(parser.format_help().split())
    # a field whose default is already None has no `none` to offer
    assert "optional pair (" not in " ".join(parser.format_help().split())


def test_from_dict_rejects_unknown_fields():
    with pytest.raises(ConfigError, match="^colour: unknown field"):
        config_lib.from_dict(Toy, {"colour": 1})
