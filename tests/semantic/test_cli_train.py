"""``curbside roads train`` / ``objects train`` through their standalone entries."""
from curbside.cli import objects_train, roads_train
from curbside.semantic import load_model


def test_roads_train_writes_a_loadable_model(sim_rides, tmp_path, capsys):
    out = tmp_path / "roads.joblib"
    one = str(sim_rides / "ride11" / "velodyne" / "000000.bin")
    code = roads_train.main([one, "--out", str(out), "--model-max-iter", "5", "--model-samples-per-class", "200",
                             "--model-stages", "1", "--cache", str(tmp_path / "c")])
    assert code == 0 and out.is_file()
    assert "trained rf" in capsys.readouterr().out
    model = load_model(out)
    assert model.model_params.max_iter == 5 and model.training["scans"] == ["000000"]
    assert model.context_estimator is None
    assert list((tmp_path / "c").glob("*.npz"))  # the feature cache was written
    # two stages (the default) need out-of-fold scans: one scan is a one-line error naming the fix
    assert roads_train.main([one, "--out", str(tmp_path / "two.joblib"), "--cache", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "at least 2 training scans" in err and "--model-stages 1" in err and "Traceback" not in err
    assert not (tmp_path / "two.joblib").exists()


def test_objects_train_refuses_a_set_without_objects(tmp_path, capsys):
    import numpy as np

    from curbside import Cloud, write

    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(-20, 20, 5000), rng.uniform(-10, 10, 5000), np.full(5000, -1.7)])
    write(Cloud(xyz, {"classification": np.full(5000, 11, dtype=np.uint8)}), tmp_path / "road.laz")
    code = objects_train.main([str(tmp_path / "road.laz"), "--out", str(tmp_path / "m.joblib")])
    err = capsys.readouterr().err
    assert code == 2 and "pole, wall, trunk, vehicle" in err and "Traceback" not in err
    assert not (tmp_path / "m.joblib").exists()


def test_bad_option_value_is_a_clear_error(sim_rides, tmp_path, capsys):
    code = roads_train.main([str(sim_rides / "ride11"), "--out", str(tmp_path / "m.joblib"), "--model-method", "svm"])
    assert code == 2 and "method" in capsys.readouterr().err
