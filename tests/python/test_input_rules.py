"""The rules for input values, and the truth of the declared dependencies, on every FMU in
dist/ through the C ABI (ctypes):

- an input a hair outside its declared range (a solver's finite-difference perturbation) is
  clamped into it with one logged fmi2Warning, and the run goes on; further outside, it is
  refused, and so is a parameter outside its range;
- NaN and infinite values are refused for every Real input and parameter, naming it;
- the dependencies that ModelStructure declares, in InitialUnknowns and in Outputs, are the
  ones the outputs show when each input is perturbed (so the XML cannot lie)."""

import math

import pytest

from conftest import DIST
from fmi2_ctypes import ERROR, OK, WARNING, Fmu
from judges import WALL_CLOCK_OUTPUTS

FMUS = sorted(DIST.glob("*.fmu"))
# Where inputs with no declared range are set: a setpoint and a measurement near it, so that
# a controller's output is not saturated and feels every input.
UNDECLARED_BASE = {"r": 1.5, "y": 1.497}
PERTURBATION = 1e-3


@pytest.fixture(params=FMUS, ids=lambda f: f.name)
def fmu(request):
    f = Fmu(request.param)
    yield f
    f.close()


def real_variables(fmu, causality):
    return [v for v in fmu.description.modelVariables if v.causality == causality and v.type == "Real"]


def base_point(fmu):
    """A value inside its range for every Real input."""
    point = {}
    for v in real_variables(fmu, "input"):
        if v.min is not None and v.max is not None:
            point[v.name] = (float(v.min) + float(v.max)) / 2
        else:
            point[v.name] = UNDECLARED_BASE.get(v.name, float(v.start or 0.0))
    return point


def in_initialization_mode(fmu, inputs, before_initialization_ends=lambda c: None):
    c = fmu.instantiate()
    assert c, fmu.log_text()
    assert fmu.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    before_initialization_ends(c)
    for name, value in inputs.items():
        assert fmu.set_real(c, name, value) == OK, fmu.log_text()
    return c


def outputs(fmu, c):
    values = {}
    for v in real_variables(fmu, "output"):
        if v.name in WALL_CLOCK_OUTPUTS:
            continue
        status, values[v.name] = fmu.get_real(c, v.name)
        assert status == OK, fmu.log_text()
    return values


def declared(unknowns):
    """{output name: the names of the inputs among its dependencies}."""
    return {u.variable.name: {d.name for d in (u.dependencies or []) if d.causality == "input"} for u in unknowns
            if u.variable.type == "Real" and u.variable.name not in WALL_CLOCK_OUTPUTS}


def observed(fmu, prepare):
    """{output name: the inputs whose perturbation moves it}, each from a fresh instance that
    `prepare(fmu, inputs)` brings to the point of reading."""
    base_inputs = base_point(fmu)
    c = prepare(fmu, base_inputs)
    base = outputs(fmu, c)
    fmu.lib.fmi2FreeInstance(c)
    moved = {name: set() for name in base}
    for name in base_inputs:
        c = prepare(fmu, base_inputs)
        assert fmu.set_real(c, name, base_inputs[name] + PERTURBATION) == OK, fmu.log_text()
        for output, value in outputs(fmu, c).items():
            if abs(value - base[output]) > 1e-12:
                moved[output].add(name)
        fmu.lib.fmi2FreeInstance(c)
    return moved


def after_one_step(fmu, inputs, before_initialization_ends=lambda c: None):
    c = in_initialization_mode(fmu, inputs, before_initialization_ends)
    assert fmu.lib.fmi2ExitInitializationMode(c) == OK, fmu.log_text()
    assert fmu.lib.fmi2DoStep(c, 0.0, 0.1, 1) == OK, fmu.log_text()
    return c


def assert_declared_as_shown(fmu, shown, declared_dependencies):
    """Every dependency an output shows is declared (no master misses a loop the model has),
    and every declared one shows (no master sees a loop the model does not have); except
    that a scheduled controller declares its weights on every input that its `scheduling`
    parameter may pick, while the default shows only the ones it picks, and so do the NARMAX
    plant's outputs, whose inputs within a step its scheduling delays and parameter file pick
    (paper.json: the same sample's), and a controller with two degrees of freedom (its
    shipped `reference_time` > 0): its reference model starts at rest at the first
    measurement, so there its error y_m - y is 0 whatever y is, and the base point leaves
    its output at the heater's lower limit, where a lower one does not show; with
    `reference_time` = 0 the same outputs show every declared input."""
    two_degrees = any(v.name == "reference_time" and float(v.start) > 0 for v in fmu.description.modelVariables)
    for output, inputs in declared_dependencies.items():
        assert shown[output] <= inputs, (output, shown[output], inputs)
        exempt = ("scheduling" in fmu.vr and output.startswith("w")) or "scheduling_delay_u" in fmu.vr or two_degrees
        if not exempt:
            assert shown[output] == inputs, (output, shown[output], inputs)
    assert set(shown) == set(declared_dependencies)


def test_initial_unknowns_declare_the_dependencies_the_outputs_show(fmu):
    assert_declared_as_shown(fmu, observed(fmu, in_initialization_mode), declared(fmu.description.initialUnknowns))


def test_outputs_declare_the_dependencies_the_outputs_show(fmu):
    assert_declared_as_shown(fmu, observed(fmu, after_one_step), declared(fmu.description.outputs))


def test_the_narmax_plant_scheduled_on_the_same_sample_shows_every_declared_dependency():
    """The NARMAX plant declares `u` and `v` for every output because a parameter may
    schedule its weights on the same sample's inputs (paper.json does); scheduled so, with
    the shipped local models, every declared dependency shows."""
    fmu = Fmu(DIST / "NarmaxPlant.fmu")

    def on_the_same_sample(c):
        for name in ("scheduling_delay_u", "scheduling_delay_v"):
            assert fmu.set_integer(c, name, 0) == OK, fmu.log_text()

    def same_sample(prepare):
        return lambda fmu, inputs: prepare(fmu, inputs, on_the_same_sample)

    try:
        for prepare, unknowns in ((in_initialization_mode, fmu.description.initialUnknowns), (after_one_step, fmu.description.outputs)):
            shown, declared_dependencies = observed(fmu, same_sample(prepare)), declared(unknowns)
            assert shown == declared_dependencies, (shown, declared_dependencies)
    finally:
        fmu.close()


def bounded_inputs(fmu):
    return [v for v in real_variables(fmu, "input") if v.max is not None]


def test_an_input_a_hair_past_its_range_is_clamped_with_one_warning(fmu):
    if not bounded_inputs(fmu):
        pytest.skip("no input with a declared range")
    for variable in bounded_inputs(fmu):
        c = in_initialization_mode(fmu, base_point(fmu))
        assert fmu.lib.fmi2ExitInitializationMode(c) == OK, fmu.log_text()
        fmu.messages.clear()
        high = float(variable.max)
        # As OMSimulator's KINSOL perturbs: by about 1.5e-8 of the value.
        assert fmu.set_real(c, variable.name, high * (1 + 1.5e-8) + 1e-8) == OK, fmu.log_text()
        warnings = [m for s, _, m in fmu.messages if s == WARNING]
        assert len(warnings) == 1 and f'"{variable.name}"' in warnings[0] and "clamped" in warnings[0], fmu.messages
        # Once per input: the next clamp is silent, and the run goes on.
        assert fmu.set_real(c, variable.name, high + 1e-8) == OK
        assert fmu.lib.fmi2DoStep(c, 0.0, 0.1, 1) == OK, fmu.log_text()
        assert len([m for s, _, m in fmu.messages if s == WARNING]) == 1, fmu.messages
        assert all(math.isfinite(value) for value in outputs(fmu, c).values())
        fmu.lib.fmi2FreeInstance(c)


def test_an_input_well_past_its_range_is_refused(fmu):
    if not bounded_inputs(fmu):
        pytest.skip("no input with a declared range")
    variable = bounded_inputs(fmu)[0]
    c = in_initialization_mode(fmu, base_point(fmu))
    assert fmu.set_real(c, variable.name, float(variable.max) + 1e-3) == ERROR
    assert f'"{variable.name}"' in fmu.log_text() and "outside its range" in fmu.log_text()
    fmu.lib.fmi2FreeInstance(c)


def test_a_parameter_past_its_range_is_refused(fmu):
    bounded = [v for v in real_variables(fmu, "parameter") if v.max is not None or v.min is not None]
    if not bounded:
        pytest.skip("no parameter with a declared range")
    variable = bounded[0]
    value = float(variable.max) + 1e-9 if variable.max is not None else float(variable.min) - 1e-9
    c = fmu.instantiate()
    assert fmu.set_real(c, variable.name, value) == ERROR
    assert f'"{variable.name}"' in fmu.log_text() and "outside its range" in fmu.log_text()
    fmu.lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_values_are_refused_for_every_input_and_parameter(fmu, value):
    for variable in real_variables(fmu, "input") + real_variables(fmu, "parameter"):
        c = fmu.instantiate()
        assert c, fmu.log_text()
        fmu.messages.clear()
        assert fmu.set_real(c, variable.name, value) == ERROR, variable.name
        text = fmu.log_text()
        assert f'"{variable.name}"' in text and "is not a finite number" in text, text
        fmu.lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("name", ["PidController", "MultipleModelController"])
def test_a_controller_with_one_degree_of_freedom_shows_every_declared_dependency(name):
    """With the reference model off (`reference_time` = 0), the error is r - y, and the
    controllers' outputs show every input they declare, in initialisation and after a step;
    except the weights (see above) and `y_reference`, which is then r alone (its
    declaration, r and y, covers the first sample of the other form, where it is y)."""
    fmu = Fmu(DIST / f"{name}.fmu")

    def one_degree(c):
        assert fmu.set_real(c, "reference_time", 0.0) == OK, fmu.log_text()

    try:
        for prepare, unknowns in ((in_initialization_mode, fmu.description.initialUnknowns), (after_one_step, fmu.description.outputs)):
            shown = observed(fmu, lambda fmu, inputs: prepare(fmu, inputs, one_degree))
            for output, inputs in declared(unknowns).items():
                if output.startswith("w") or output == "y_reference":
                    assert shown[output] <= inputs, (output, shown[output], inputs)
                else:
                    assert shown[output] == inputs, (output, shown[output], inputs)
            assert shown["y_reference"] == {"r"}
    finally:
        fmu.close()
