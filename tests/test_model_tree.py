"""The rigid-body tree (igen_cli.model.tree): immutable, validated, its arrays what the algorithms read."""

import numpy as np
import pytest

from _trees import ALL_TREES, GEARED, GEARED_MOTORS, geared
from igen_cli.errors import ModelError
from igen_cli.model.tree import Body, RigidBodyTree


@pytest.mark.parametrize("name", sorted(ALL_TREES))
def test_tree_is_immutable_and_float(name):
    tree = ALL_TREES[name]()
    assert isinstance(tree.bodies, tuple) and isinstance(tree.motors, tuple) and isinstance(tree.wheels, tuple)
    for key in ("mass", "com0", "inertia0", "axis0", "origin0", "ratio", "coupling"):
        a = getattr(tree, key)
        assert a.dtype == np.float64 and not a.flags.writeable, key
    assert tree.parent.dtype == tree.motor_index.dtype == np.int64 and tree.ancestors.dtype == bool
    assert tree.parent[0] == -1 and tree.motor_index[0] == -1
    for a in (tree.parent, tree.motor_index, tree.ancestors):
        assert not a.flags.writeable
    np.testing.assert_array_equal(tree.axis0[0], 0.0)          # the frame has no joint
    assert tree.ratio[0] == 0.0 and not tree.coupling[0].any()


def test_lists_become_tuples_and_integer_parameters_floats():
    bodies = [Body("frame", 1, com=(0, 0, 0), inertia=((1, 0, 0), (0, 1, 0), (0, 0, 1))),
              Body("w", 1, com=(0, 0, 1), inertia=((1, 0, 0), (0, 1, 0), (0, 0, 2)), parent="frame",
                   axis=(0, 0, 1), origin=(0, 1, 0), motor="m", ratio=2)]
    tree = RigidBodyTree(bodies, ["m"], wheels=["m"])
    assert tree.bodies == tuple(bodies) and tree.motors == ("m",) and tree.wheels == ("m",)
    assert tree.mass.dtype == tree.com0.dtype == tree.inertia0.dtype == tree.origin0.dtype == np.float64
    assert tree.axis0.dtype == tree.ratio.dtype == np.float64
    assert tree.coupling.tolist() == [[0.0], [2.0]]


def test_unknown_wheel_is_refused():
    with pytest.raises(ModelError, match=r"wheels \['nope'\] are not motors \['outer', 'inner', 'wheel'\]"):
        RigidBodyTree([Body(**b) for b in GEARED], GEARED_MOTORS, wheels=("nope",))


def test_coupling_and_ancestors_of_the_geared_tree():
    tree = geared()
    # joint rate = coupling @ q_dot: the counterweight rides the wheel motor at -1.25
    np.testing.assert_array_equal(tree.coupling[:, 2], [0.0, 0.0, 0.0, 3.0, -1.25])
    np.testing.assert_array_equal(tree.coupling[:, 0], [0.0, 2.0, 0.0, 0.0, 0.0])
    # the wheel's path from the frame: outer, inner, wheel; the counterweight's: outer, counterweight
    assert tree.ancestors[3].tolist() == [False, True, True, True, False]
    assert tree.ancestors[4].tolist() == [False, True, False, False, True]
    assert tree.body("inner").ratio == -0.8
    with pytest.raises(KeyError):
        tree.body("nope")
    assert tree.n_motors == 3 and tree.total_mass == pytest.approx(0.65, rel=1e-15)


_F = dict(name="frame", mass=1.0, inertia=((1e-3, 0, 0), (0, 1e-3, 0), (0, 0, 1e-3)))
_W = dict(name="w", mass=0.1, parent="frame", axis=(0.0, 0.0, 1.0), motor="m")


@pytest.mark.parametrize("bodies,motors,message", [
    ([], ("m",), "a device needs at least the frame body"),
    ([dict(_W, name="x"), _F], ("m",), "body 'x': the first body is the frame and has no parent"),
    ([_F, _W], ("m", "m"), r"duplicate motor names in \['m', 'm'\]"),
    ([_F, _W, _W], ("m",), "duplicate body name 'w'"),
    ([_F, dict(_W, mass=-0.1)], ("m",), r"body 'w': mass must be finite and >= 0, got -0.1"),
    ([_F, dict(_W, mass=float("nan"))], ("m",), "body 'w': mass must be finite"),
    ([_F, dict(_W, inertia=((1e-3, 2e-9, 0), (0, 1e-3, 0), (0, 0, 1e-3)))], ("m",),
     "body 'w': inertia must be a symmetric 3x3 matrix"),
    ([_F, dict(_W, inertia=((1e-3, 0), (0, 1e-3)))], ("m",), "body 'w': inertia must be a symmetric 3x3 matrix"),
    ([_F, dict(_W, parent="ghost")], ("m",), "body 'w': parent 'ghost' must be a body listed before it"),
    ([_F, dict(_W, parent=None)], ("m",), "body 'w': parent None must be a body listed before it"),
    ([_F, dict(_W, axis=(0.0, 0.0, 1.001))], ("m",), "body 'w': joint axis must be a unit 3-vector"),
    ([_F, dict(_W, axis=None)], ("m",), "body 'w': joint axis must be a unit 3-vector, got None"),
    ([_F, dict(_W, motor="z")], ("m",), r"body 'w': motor 'z' is not one of \['m'\]"),
    ([_F, dict(_W, ratio=0.0)], ("m",), "body 'w': ratio must be finite and non-zero"),
    ([_F, _W], ("m", "idle"), r"motors \['idle'\] drive no joint"),
    ([dict(_F, mass=0.0), dict(_W, mass=0.0)], ("m",), "the device has no mass"),
])
def test_invalid_trees_are_refused_with_their_reason(bodies, motors, message):
    with pytest.raises(ModelError, match="^" + message):
        RigidBodyTree([Body(**b) for b in bodies], motors)


def test_symmetry_tolerance_is_tight():
    """Off-diagonal pairs must agree to 1e-9 relative, or 1e-15 kg m^2 absolute (rounding only)."""
    def tree(i01, i10):
        w = dict(_W, inertia=((1e-3, i01, 0), (i10, 1e-3, 0), (0, 0, 1e-3)))
        return RigidBodyTree([Body(**_F), Body(**w)], ("m",))
    tree(1e-4, 1e-4 * (1 + 1e-12))
    tree(0.0, 5e-16)
    for i01, i10 in ((1e-4, 1e-4 * (1 + 1e-7)), (0.0, 1e-14)):
        with pytest.raises(ModelError, match="symmetric"):
            tree(i01, i10)
