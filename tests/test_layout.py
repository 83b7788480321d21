"""The named C interface (kernels.h, fast.h): Python's reading of the
headers against the compiler's, and filling by name."""

import ctypes
import dataclasses
import shutil
import subprocess

import numpy as np
import pytest

from fjr_fmu import native
from fjr_fmu.native import layout
from fjr_fmu.fmu.components import BY_NAME
from fjr_fmu.model.parameters import Integration, Payload, Robot, Setup, Wall
from fjr_fmu.model.plant import Plant, initial_state, rk4_guard

pytestmark = pytest.mark.skipif(native.kernels() is None, reason="no C compiler here")


def _members(cls, prefix=""):
    """(C member designator, offset, size) of every member, nested ones too."""
    for name, ctype in cls._fields_:
        member = getattr(cls, name)
        yield prefix + name, member.offset, member.size
        if isinstance(ctype, type) and issubclass(ctype, ctypes.Structure):
            for inner, offset, size in _members(ctype, f"{prefix}{name}."):
                yield inner, member.offset + offset, size


def test_every_member_has_the_offset_and_size_the_compiler_gives(tmp_path):
    # The compiler is the judge: offsetof and sizeof of every member of
    # every struct as this module read it, printed by a C program.
    cc = shutil.which("cc")
    structs = layout.header().structs
    lines, expected = [], []
    for name, cls in structs.items():
        lines.append(f'printf("%zu\\n", sizeof({name}));')
        expected.append(ctypes.sizeof(cls))
        for member, offset, size in _members(cls):
            lines.append(f'printf("%zu %zu\\n", offsetof({name}, {member}), '
                         f'sizeof((({name} *)0)->{member}));')
            expected.append(f"{offset} {size}")
    program = tmp_path / "layout.c"
    program.write_text('#include <stddef.h>\n#include <stdio.h>\n#include "fast.h"\n'
                       '#include "kernels.h"\n#include "master.h"\nint main(void) {\n' + "\n".join(lines)
                       + "\nreturn 0;\n}\n")
    subprocess.run([cc, f"-I{native.SOURCE.parent}", str(program), "-o", str(tmp_path / "layout")],
                   check=True)
    printed = subprocess.run([str(tmp_path / "layout")], capture_output=True, text=True,
                             check=True).stdout.split("\n")
    assert printed[:-1] == [str(e) for e in expected]
    assert len(structs) >= 20 and {"fjr_fast_t", "fjr_controller_t"} <= set(structs)


def test_reordered_dataclass_fields_change_nothing():
    robot = Robot().with_payload(Payload())
    fields = list(reversed(dataclasses.fields(Robot)))
    Reordered = dataclasses.make_dataclass(
        "Robot", [(f.name, float, dataclasses.field(default=getattr(robot, f.name))) for f in fields])
    shuffled = Reordered()
    assert [f.name for f in dataclasses.fields(shuffled)][0] == "Im2"
    np.testing.assert_array_equal(layout.pack("fjr_robot_t", shuffled), layout.pack("fjr_robot_t", robot))
    # and through a kernel: the plant's compiled RK4 step, bit for bit
    state = initial_state(Setup())
    tau = np.array([3.0, -1.0])
    ours = rk4_guard(Plant(robot, Wall(), Integration()), state.Y, tau, True, 1e-3)
    theirs = rk4_guard(Plant(shuffled, Wall(), Integration()), state.Y, tau, True, 1e-3)
    np.testing.assert_array_equal(ours[0], theirs[0])
    assert ours[1] == theirs[1]


def test_a_field_removed_from_the_header_is_an_error(monkeypatch):
    text = "\n".join(p.read_text() for p in layout.HEADERS)
    assert "Im1, Im2; } fjr_robot_t;" in text
    broken = layout.Header(text.replace("Im1, Im2; } fjr_robot_t;", "Im1; } fjr_robot_t;"))
    monkeypatch.setattr(layout, "header", lambda: broken)
    with pytest.raises(layout.LayoutError, match=r"fjr_robot_t has no field for Robot.Im2"):
        layout.pack("fjr_robot_t", Robot())
    with pytest.raises(layout.LayoutError, match=r"fjr_robot_t is 104 bytes in the compiled "
                                                 r"library, 96 as read"):
        layout.check_sizes(native.kernels())


def test_a_field_without_a_value_is_an_error():
    with pytest.raises(layout.LayoutError, match=r"no value for fjr_plant_t.integration"):
        layout.pack("fjr_plant_t", robot=Robot(), wall=Wall())
    with pytest.raises(layout.LayoutError, match=r"fjr_wall_t.model = 'sticky': no FJR_STICKY"):
        layout.pack("fjr_wall_t", {"model": "sticky", "x_w": 0.5, "k_w": 1.0, "c_w": 0.0,
                                   "n": [1, 0], "t": [0, 1]})


def test_choices_go_by_their_enum_names():
    enums = layout.header().enums
    for model in ("rigid", "compliant", "none"):
        packed = layout.View("fjr_wall_t", layout.pack("fjr_wall_t", Wall(model=model)))
        assert packed.model == enums[f"FJR_{model.upper()}"]
        np.testing.assert_array_equal(packed.n, Wall.n)


def test_pointers_check_what_they_point_at():
    params = layout.pack("fjr_transform_t", robot=Robot(), wall=Wall())
    with pytest.raises(layout.LayoutError, match=r"fjr_transform_args_t.y points at a "
                                                 r"fjr_measurement_t of 72 bytes, got 64"):
        layout.pointers("fjr_transform_args_t", {"params": params, "y": np.zeros(8),
                                                 "out": np.zeros(9)})
    with pytest.raises(layout.LayoutError, match=r"no array for fjr_transform_args_t.out"):
        layout.pointers("fjr_transform_args_t", {"params": params, "y": np.zeros(9)})


@pytest.mark.parametrize("component", ["plant", "estimator", "controller"])
def test_the_compiled_steps_name_exactly_the_declared_variables(component):
    d = BY_NAME[component]
    assert sorted(layout.slots(f"fjr_{component}_in_t")) == sorted(v.name for v in d.inputs)
    assert sorted(layout.slots(f"fjr_{component}_out_t")) == sorted(v.name for v in d.outputs)
