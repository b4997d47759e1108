"""Small simulated rides for the learned classifier's tests (VLP-16 frames with curbside labels)."""
import pytest


@pytest.fixture(scope="session")
def sim_rides(tmp_path_factory):
    """Two short simulated rides: seed 11 (training, 3 frames) and seed 12 (held out, 1 frame)."""
    from curbside.simulate.ride import simulate_ride
    from curbside.simulate.scene import generate_street

    root = tmp_path_factory.mktemp("semantic_sim")
    for seed, frames in ((11, 3), (12, 1)):
        simulate_ride(generate_street(seed, length=40.0), seed, n_frames=frames).write(root / f"ride{seed}")
    return root


@pytest.fixture(scope="session")
def tiny_model(sim_rides):
    """A small gradient-boosting model trained on ride 11."""
    from curbside.semantic import ModelParams, train

    return train([sim_rides / "ride11"], params=ModelParams(max_iter=40, samples_per_class=400),
                 required=("road", "sidewalk", "wall"))
