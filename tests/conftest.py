"""Shared fixtures of the model tests: the default parameter set and the two variants."""


import pytest


@pytest.fixture(scope="session")
def params():
    from twin import params as params_mod

    return params_mod.load()


@pytest.fixture(scope="session")
def twin_model(params):
    from twin.model.car import CarModel

    return CarModel(params, variant="twin")


@pytest.fixture(scope="session")
def free_model(params):
    from twin.model.car import CarModel

    return CarModel(params, variant="free")


@pytest.fixture(scope="session")
def twin_linear(twin_model):
    from twin.model.linear import linearize

    return linearize(twin_model)
