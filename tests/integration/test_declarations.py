"""Smoke tests of every built-in system's declaration: every preset's predictors build, every
task's settings of every preset build its OCP for every controller's model (the whole
experiments run in ``tests/e2e``)."""

import jax
import numpy as np
import pytest

from hypermpc.experiment import get_system
from hypermpc.models.residual import residual_model
from hypermpc.mpc import IpoptOptions, RTIOptions, SQPOptions
from hypermpc.predictors import HistoryNormaliser, build_predictor
from hypermpc.predictors.specs import _residual_spec

SYSTEMS = ("pendulum", "drone", "f1tenth", "racing")


def _normaliser(model):
    return HistoryNormaliser.fit(model, np.ones((1, model.nx)), np.ones((1, model.nu)))


def _episodes(model, n=400):
    """One recorded episode at rest (quaternion states at the identity), for a task whose
    references come from the data."""
    from hypermpc.data import Dataset, DatasetSchema, Episode

    states = np.zeros((n, model.nx))
    names = list(model.state_names)
    if "qw" in names:
        states[:, names.index("qw")] = 1.0
    schema = DatasetSchema(model=model.name, sample_time=0.01,
                           states={s: s for s in model.state_names},
                           controls={c: c for c in model.control_names})
    return Dataset(schema, (Episode("e0", np.arange(n) * 0.01, states,
                                    np.zeros((n, model.nu))),))


@pytest.mark.parametrize("name", SYSTEMS)
def test_every_preset_builds_every_predictor(name):
    system = get_system(name)
    model, norm = system.model, _normaliser(system.model)
    for preset in system.presets.values():
        assert preset.names and set(preset.names) <= set(system.predictor_names)
        res = None
        for spec in preset.predictors + preset.extras:
            theta = None
            if spec.residual is not None:  # on top of the preset's trained `res`
                theta = np.asarray(res.theta_const)
            predictor = build_predictor(spec, model, norm, horizon=preset.horizon,
                                        theta_init=theta, key=jax.random.PRNGKey(0),
                                        sample_time=0.01)
            assert predictor.model.nx == model.nx, (preset.name, spec.name)
            if spec.name == "res":
                res = predictor
            config = preset.train_config(spec.name)
            assert config.epochs >= 1 and spec.batch_size >= 1


@pytest.mark.parametrize("name", SYSTEMS)
def test_every_task_builds_its_ocp_for_every_controller(name):
    system = get_system(name)
    for task_decl in system.tasks:
        for preset_name in task_decl.settings:
            settings = task_decl.settings_for(preset_name)
            task = task_decl.task(settings, _episodes(system.model)) if task_decl.needs_data \
                else task_decl.task(settings)
            models = {task.model.name: task.model}
            preset = system.preset(preset_name)
            for spec in preset.predictors:
                if spec.name not in task_decl.controllers:
                    continue
                if spec.kind == "residual" or spec.residual is not None:
                    config = spec.architecture if spec.kind == "residual" else spec.residual
                    models["residual"] = residual_model(
                        task.model, task.model.nominal,
                        _residual_spec(config, _normaliser(task.model), jax.random.PRNGKey(0)))
            for model in models.values():
                ocp = task.ocp(model)
                # the predictor's θ, with what the task appends (e.g. a track's curvature)
                theta = np.tile(model.nominal, (ocp.n_nodes, 1))
                stage = task.ocp_parameters(theta, np.zeros(ocp.nx), None)
                assert ocp.n_nodes >= 1 and stage.shape == (ocp.n_nodes, ocp.n_params), \
                    model.name
                np.testing.assert_array_equal(stage[:, :model.n_params], theta)
            options = task.solver_options()
            assert isinstance(options, RTIOptions | SQPOptions | IpoptOptions), options
            for controller in task_decl.controllers:  # names the experiment can run
                assert controller in preset.names or task_decl.oracle(controller)
