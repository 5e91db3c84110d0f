"""Values given for FMU variables (``--param``, ``--seed``, SSV values) converted to their FMI type
before anything runs. Expected: FMI 2.0 fmi2Integer is a C int, so [-2**31, 2**31 - 1]; a value
outside would wrap modulo 2**32 in the FMU (4294967296 ran as seed 0) and must be refused by name."""
import pytest

from cosim.values import INT_MAX, INT_MIN, Variable, convert


def integer(name="seed"):
    return Variable(name, 0, "Integer", "parameter", "fixed", None, 0)


@pytest.mark.parametrize("value, expected", [("0", 0), (7, 7), (7.0, 7), ("2147483647", INT_MAX),
                                             (-2**31, INT_MIN), ("-2147483648", INT_MIN), ("+5", 5)])
def test_integers_in_range_are_exact(value, expected):
    assert convert(integer(), value) == expected and type(convert(integer(), value)) is int


@pytest.mark.parametrize("value", ["4294967296", 4294967296, "4294967306", 2**31, -2**31 - 1, 1e300,
                                   "9007199254740993"])
def test_integers_out_of_range_are_refused_with_the_range(value):
    with pytest.raises(ValueError, match=r"seed = .* out of range: an FMI 2.0 Integer is 32-bit, "
                                         r"in \[-2147483648, 2147483647\]"):
        convert(integer(), value)


@pytest.mark.parametrize("value", ["1.5", 2.5, "ten", float("nan"), float("inf"), None])
def test_non_integers_are_refused_by_name(value):
    with pytest.raises(ValueError, match=r"^seed = .* is not a valid Integer value$"):
        convert(integer(), value)
