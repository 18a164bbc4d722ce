import pytest
from oracles import E_MAX, PAPER

from piezoavc.hysteresis import PreisachModel
from piezoavc.hysteresis.weights import grid_nodes, parametric_weights


@pytest.fixture(scope="session")
def paper_nodes():
    return grid_nodes(-E_MAX, E_MAX, 51)


@pytest.fixture(scope="session")
def paper_weights(paper_nodes):
    return parametric_weights(paper_nodes, **PAPER, kappa=2.05)


@pytest.fixture(params=["none", "linear"])
def paper_model(request):
    return PreisachModel.from_parameters(**PAPER, e_min=-E_MAX, e_max=E_MAX, n=51, kappa=2.05,
                                         interpolation=request.param)
