import numpy as np
import pytest
import torch

from morphdistill.controllers import (
    ControllerFileError,
    UnknownControllerError,
    get_flat,
    global_fc_forward,
    init_params,
    load_controller,
    make_model,
    n_params,
    save_controller,
    set_flat,
)


def test_parameter_counts():
    assert n_params("global_fc") == 7289
    assert n_params("modular_fc") == 6593
    assert n_params("global_tx") == 200641


def test_unknown_kind():
    with pytest.raises(UnknownControllerError, match="unknown controller kind 'gnn'"):
        n_params("gnn")


@pytest.mark.parametrize("kind", ["global_fc", "modular_fc", "global_tx"])
def test_flat_view_round_trip_and_output_range(kind, rng):
    p = init_params(kind, rng)
    model = make_model(kind, p)
    np.testing.assert_array_equal(get_flat(model), p)
    q = p + 1.0
    set_flat(model, q)
    np.testing.assert_array_equal(get_flat(model), q)
    shape = {"global_fc": (3, 201), "modular_fc": (3, 73), "global_tx": (3, 25, 9)}[kind]
    x = torch.from_numpy(rng.normal(size=shape) * 5)
    with torch.no_grad():
        y = model(x).numpy()
    assert y.dtype == np.float64
    assert np.all(y >= 0.6) and np.all(y <= 1.6)
    with pytest.raises(ValueError, match="must have shape"):
        set_flat(model, p[:-1])


def test_init_is_seeded_and_differs_by_seed():
    a = init_params("global_fc", np.random.default_rng(1))
    b = init_params("global_fc", np.random.default_rng(1))
    c = init_params("global_fc", np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_batched_numpy_forward_equals_torch(rng):
    params = np.stack([init_params("global_fc", rng) * 3 for _ in range(16)])
    obs = rng.normal(size=(16, 201))
    batched = global_fc_forward(params, obs)
    for i in range(16):
        with torch.no_grad():
            ref = make_model("global_fc", params[i])(torch.from_numpy(obs[i : i + 1]))[0].numpy()
        np.testing.assert_allclose(batched[i], ref, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match=r"observations must have shape \(16, 201\)"):
        global_fc_forward(params, obs[:, :-1])


def test_transformer_positions_are_fixed_not_trained():
    model = make_model("global_tx")
    names = [n for n, _ in model.named_parameters()]
    assert not any("position" in n for n in names)
    assert model.positions.shape == (25, 64)


def test_controller_file_round_trip(tmp_path, rng):
    p = init_params("modular_fc", rng)
    path = save_controller(tmp_path / "sub" / "m.npz", "modular_fc", p, {"teachers": 3})
    kind, q, meta = load_controller(path)
    assert kind == "modular_fc" and meta == {"teachers": 3}
    np.testing.assert_array_equal(p, q)
    with pytest.raises(ControllerFileError, match="not found"):
        load_controller(tmp_path / "nope.npz")


def test_unique_rows_is_bitwise_first_seen_and_inverts():
    from morphdistill.controllers import unique_rows

    rng = np.random.default_rng(3)
    base = rng.normal(size=(4, 300))
    late = base[1].copy()
    late[250] += 1e-12  # equal to row 1 in its first 128 bytes (16 columns), not after
    zero = base[2].copy()
    zero[5] = 0.0
    negz = zero.copy()
    negz[5] = -0.0  # == 0.0, but another bit pattern: kept apart
    rows = np.stack([base[3], base[1], late, base[1], zero, negz, base[3], late])
    table, inverse = unique_rows(rows)
    assert table.shape == (5, 300)
    assert inverse.tolist() == [0, 1, 2, 1, 3, 4, 0, 2]
    assert table[inverse].tobytes() == rows.tobytes()
    np.testing.assert_array_equal(table[0], base[3])  # first seen first
    with pytest.raises(ValueError, match="2-D"):
        unique_rows(rows[0])
