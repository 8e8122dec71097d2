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
    assert tree.parent.dtype == np.int64 and tree.parent[0] == -1
    np.testing.assert_array_equal(tree.axis0[0], 0.0)          # the frame has no joint
    assert tree.ratio[0] == 0.0 and not tree.coupling[0].any()


def test_lists_become_tuples_and_integer_parameters_floats():
    bodies = [Body("frame", 1, com=(0, 0, 0), inertia=((1, 0, 0), (0, 1, 0), (0, 0, 1))),
              Body("w", 1, parent="frame", axis=(0, 0, 1), motor="m", ratio=2)]
    tree = RigidBodyTree(bodies, ["m"], wheels=["m"])
    assert tree.bodies == tuple(bodies) and tree.motors == ("m",) and tree.wheels == ("m",)
    assert tree.mass.dtype == tree.com0.dtype == tree.inertia0.dtype == tree.origin0.dtype == np.float64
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
