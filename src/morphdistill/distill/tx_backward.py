"""The Global Tx training step written out: forward and closed-form backward, no autograd graph.

`GlobalTx` (`controllers.models`) is 4 post-norm `nn.TransformerEncoderLayer`s of 8 heads of
width 8 over 25 tokens. In autograd its float32 step spends about two thirds of the time outside
the linear layers (the attention's per-op copies, the masked-row checks of its safe softmax, one
graph node per small op). `tx_backward` computes the same loss and writes the same gradient into
each parameter's `.grad` (tested against autograd to float32 rounding) with few, large ops:

* each layer's Q, K, V as one (B*25, 64) x (64, 192) product, then one copy into head-major
  (3, B*8, 25, 8) blocks (the bias added in the copy), so every attention product is one
  contiguous batched product (the scale 1/sqrt(8) folded into it);
* softmax as exp / row sum (`_softmax_`: no row max, with a fallback to the safe kernel), its
  backward, LayerNorm and its backward as torch's own kernels;
* float32 on the CPU: the forward's products as MKL's with each weight transposed once per step
  (`TxParams.refresh`: a (d_in, d_out) right operand ran 10-25% faster than the weight's
  transposed view), their bias, ReLU and residual in one numba pass each, and the copies between
  token-major rows and head-major blocks as numba loops (`_kernels`: about twice torch's
  strided copy of these 8-value runs); float64 (the tests' reference) and the GPU keep
  torch's products;
* per weight one product for its gradient and one for the input gradient, as `mlp_backward`
  (the residual's gradient accumulated in place); the bias gradients as products with a ones
  vector; the embedding's gradient from the first layer's Q, K, V gradient (products with 9
  columns) instead of that layer's input gradient;
* every large intermediate in buffers reused from step to step (`_Workspace`).

`threads` > 1 splits the batch into row blocks stepped at once on that many threads.

The parameters and their `.grad` stay the model's own tensors, so Adam (`FusedAdamStep`),
checkpoints, resume and the saved student are unchanged; only the step's arithmetic differs (in
float32 rounding) from autograd's.
"""

from __future__ import annotations

import math

import torch

_KERNELS = None


def _kernels():
    """The numba loops of the CPU path (compiled, cached, on first use; they release the GIL, for
    the split batch's threads): the copies between the token-major rows and the head-major blocks
    (torch's strided copy moves these 8-value runs at about half the speed of a plain copy; a
    loop over the runs at about a plain copy's, measured on one core), and the forward products'
    epilogues (bias, ReLU, residual: one pass each, as oneDNN's fused ops)."""
    global _KERNELS
    if _KERNELS is None:
        import numba as nb
        import numpy as np

        opts = {"nogil": True, "cache": True, "boundscheck": False}

        @nb.njit(**opts)
        def qkv_bias_to_blocks(src, bias, dst):  # (b, t, 3, h, e) + (3, h, e) -> (3, b, h, t, e)
            nb_, nt, nj, nh, ne = src.shape
            for b in range(nb_):
                for t in range(nt):
                    for j in range(nj):
                        for h in range(nh):
                            for e in range(ne):
                                dst[j, b, h, t, e] = src[b, t, j, h, e] + bias[j, h, e]

        @nb.njit(**opts)
        def bias_relu_(x, bias):  # x (m, n) = relu(x + bias), in place
            m, n = x.shape
            for r in range(m):
                for c in range(n):
                    v = x[r, c] + bias[c]
                    x[r, c] = v if v > 0 else 0

        @nb.njit(**opts)
        def bias_residual_(x, bias, res):  # x (m, n) = (x + bias) + res, in place
            m, n = x.shape
            for r in range(m):
                for c in range(n):
                    x[r, c] = (x[r, c] + bias[c]) + res[r, c]

        @nb.njit(**opts)
        def relu_backward_(df, f, colsum, part):  # df *= f > 0; colsum = df's column sums
            m, n = df.shape  # (partial sums of 25 rows in df's type, added up in float64)
            total = np.zeros(n)
            for r0 in range(0, m, 25):
                part[:] = 0
                for r in range(r0, min(m, r0 + 25)):
                    for c in range(n):
                        v = df[r, c] if f[r, c] > 0 else df.dtype.type(0)
                        df[r, c] = v
                        part[c] += v
                for c in range(n):
                    total[c] += part[c]
            for c in range(n):
                colsum[c] = total[c]

        # the row sum over 25 values in any order (vectorized): the only reassociation here
        sums = {**opts, "fastmath": {"reassoc", "contract", "nsz"}, "error_model": "numpy"}

        @nb.njit(**sums)
        def normalize_rows_(s):  # s (n, t, u) /= its row sums; False where a sum is out of range
            n, t, u = s.shape
            ok = True
            for i in range(n):
                for r in range(t):
                    acc = s[i, r, 0]
                    for j in range(1, u):
                        acc += s[i, r, j]
                    ok &= acc > 1e-30 and acc < 1e30
                    inv = 1 / acc
                    for j in range(u):
                        s[i, r, j] *= inv
            return ok

        @nb.njit(**opts)
        def blocks_to_qkv(src, dst):  # (3, b, h, t, e) -> (b, t, 3, h, e)
            nj, nb_, nh, nt, ne = src.shape
            for b in range(nb_):
                for t in range(nt):
                    for j in range(nj):
                        for h in range(nh):
                            for e in range(ne):
                                dst[b, t, j, h, e] = src[j, b, h, t, e]

        @nb.njit(**opts)
        def swap12(src, dst):  # (b, x, y, e) -> (b, y, x, e)
            nb_, nx, ny, ne = src.shape
            for b in range(nb_):
                for y in range(ny):
                    for x in range(nx):
                        for e in range(ne):
                            dst[b, y, x, e] = src[b, x, y, e]

        _KERNELS = {
            "bias_to_blocks": qkv_bias_to_blocks,
            "bias_relu_": bias_relu_,
            "bias_residual_": bias_residual_,
            "from_blocks": blocks_to_qkv,
            "relu_backward_": relu_backward_,
            "normalize_rows_": normalize_rows_,
            "swap12": swap12,
        }
    return _KERNELS


class TxParams:
    """The tensors of a `GlobalTx` the step reads: its parameters (the model's own tensors) and its
    fixed positions. None from `tx_params` when the model is not a plain `GlobalTx`."""

    def __init__(self, model) -> None:
        self.model = model
        self.d = model.d_model
        self.embed = (model.embed.weight, model.embed.bias)
        self.positions = model.positions
        self.ws = {}  # block -> `_Workspace` of its shape
        self.pool, self.pool_size = None, 1  # the threads of a split batch (`tx_backward`)
        self.head = (model.head.weight, model.head.bias)
        self.layers = []
        for layer in model.encoder.layers:
            att = layer.self_attn
            self.heads = att.num_heads
            self.layers.append(
                {
                    "in": (att.in_proj_weight, att.in_proj_bias),
                    "out": (att.out_proj.weight, att.out_proj.bias),
                    "ff1": (layer.linear1.weight, layer.linear1.bias),
                    "ff2": (layer.linear2.weight, layer.linear2.bias),
                    "ln1": (layer.norm1.weight, layer.norm1.bias, layer.norm1.eps),
                    "ln2": (layer.norm2.weight, layer.norm2.bias, layer.norm2.eps),
                }
            )
        self.transposed = None  # per layer {name: weight.t() contiguous}, set by `refresh`

    def refresh(self) -> None:
        """Copy each layer's weights transposed (in, out, ff1, ff2: (d_in, d_out) contiguous),
        before each step: MKL's products with such a right operand ran 10-25% faster on these
        shapes than with the weight's transposed view (one core, float32)."""
        with torch.no_grad():
            if self.transposed is None:
                self.transposed = [
                    {k: lp[k][0].t().contiguous() for k in ("in", "out", "ff1", "ff2")}
                    for lp in self.layers
                ]
                return
            for lt, lp in zip(self.transposed, self.layers, strict=True):
                for k, w in lt.items():
                    w.copy_(lp[k][0].t())


def tx_params(model) -> TxParams | None:
    """A `TxParams` for `model` if it is a `GlobalTx` of the shape `tx_backward` writes out
    (post-norm layers, ReLU, no dropout, no final norm, self-attention with one in-projection and
    biases), else None (the caller keeps autograd)."""
    import torch.nn.functional as F
    from torch import nn

    from morphdistill.controllers.models import GlobalTx

    if type(model) is not GlobalTx or model.encoder.norm is not None:
        return None
    for layer in model.encoder.layers:
        att = layer.self_attn
        if (
            type(layer) is not nn.TransformerEncoderLayer
            or layer.norm_first
            or layer.activation is not F.relu
            or layer.dropout.p != 0.0
            or layer.dropout1.p != 0.0
            or layer.dropout2.p != 0.0
            or att.dropout != 0.0
            or not att.batch_first
            or not att._qkv_same_embed_dim
            or att.in_proj_bias is None
            or att.bias_k is not None
            or att.add_zero_attn
        ):
            return None
    return TxParams(model)


def tokens_from_rows(obs):
    """Global views (B, 201) (a tensor, any row stride) -> tokens (B, 25, 9): each cell's 8
    features + time, as `sim.observation.global_to_tokens`."""
    b = obs.shape[0]
    cells = obs[:, :-1].reshape(b, 25, 8)
    t = obs[:, -1:].unsqueeze(1).expand(b, 25, 1)
    return torch.cat([cells, t], dim=2)


class _Workspace:
    """Buffers of one batch shape, reused from step to step: a fresh (3200, 256) float32 tensor
    costs about as much as the pass that fills it (first-touch page faults), so every large
    intermediate of `tx_backward` is written into one of these (`out=`, in place)."""

    def __init__(self, p: TxParams, b: int, t: int, like, layers: int | None = None) -> None:
        d, ff = p.d, p.layers[0]["ff1"][0].shape[0]
        m, bh, hd = b * t, b * p.heads, d // p.heads

        def new(*shape):
            return torch.empty(shape, dtype=like.dtype, device=like.device)

        self.key = (b, t, like.dtype, like.device)
        self.x0 = new(m, d)
        self.qkv = new(m, 3 * d)
        self.o = new(bh, t, hd)
        self.rs = new(bh, t, 1)
        self.saved = []
        for _ in range(len(p.layers) if layers is None else layers):
            self.saved.append(
                {
                    "blocks": new(3, bh, t, hd),
                    "att": new(bh, t, t),
                    "a": new(m, d),
                    "r1": new(m, d),
                    "f1": new(m, ff),
                    "r2": new(m, d),
                }
            )
        self.dx, self.da = new(m, d), new(m, d)
        self.df1 = new(m, ff)
        self.colsum = new(ff)
        self.do = new(bh, t, hd)
        self.dblocks = new(3, bh, t, hd)
        self.datt, self.ds = new(bh, t, t), new(bh, t, t)
        self.dqkv = new(m, 3 * d)
        self.grads = {}  # a block's gradients (parameter -> tensor) when the batch is split
        self.ones = torch.ones(m, dtype=like.dtype, device=like.device)  # bias sums as products
        self.kernels = _kernels() if like.device.type == "cpu" else None
        # float32 on the CPU: the products as MKL's on transposed weights, numba epilogues
        self.fused = (
            self.kernels is not None
            and like.dtype == torch.float32
            and torch.backends.mkldnn.is_available()
        )

    def grad(self, param):
        """This block's gradient buffer of `param` (created on first use)."""
        if param not in self.grads:
            self.grads[param] = torch.empty_like(param)
        return self.grads[param]


def _grad(param):
    """`param.grad`, created (uninitialized) if missing: the gradients are written into it."""
    if param.grad is None or param.grad.shape != param.shape or param.grad.dtype != param.dtype:
        param.grad = torch.empty_like(param)
    return param.grad


def _set_grad(param, value) -> None:
    param.grad = value


def _softmax_(s, rs):
    """Softmax over the last axis of the scores `s`, in place. exp(s) / sum without subtracting
    each row's max (the max costs as much as the rest of this 25-wide softmax); where a row sum
    over- or underflows (scores beyond about +-80), the whole tensor is redone the safe way."""
    torch.exp(s, out=s)
    if s.dtype == torch.float32 and s.device.type == "cpu":
        # the row sums, their range check and the division in one pass (torch: 3 and a sync)
        return s if _kernels()["normalize_rows_"](s.numpy()) else None
    torch.sum(s, -1, keepdim=True, out=rs)
    lo, hi = torch.aminmax(rs)
    if float(lo) > 1e-30 and float(hi) < 1e30:
        return s.mul_(rs.reciprocal_())
    return None


def _forward(p: TxParams, ws: _Workspace, tokens, keep: bool):
    """The encoder's output (b * 25, d) for `tokens` (b, 25, 9), and each layer's input. With
    `keep` every layer's intermediates stay in `ws.saved` for the backward."""
    aten = torch.ops.aten
    b, t, _ = tokens.shape
    d, h = p.d, p.heads
    hd = d // h
    m = b * t
    scale = 1.0 / math.sqrt(hd)
    we, be = p.embed
    tok = tokens.reshape(m, -1)
    # x = embed(tokens) * sqrt(d) + positions
    x = torch.addmm(be, tok, we.t(), out=ws.x0).mul_(math.sqrt(d))
    x.view(b, t, d).add_(p.positions)
    inputs = []
    for i, lp in enumerate(p.layers):
        sv = ws.saved[i if keep else 0]  # without `keep` the layers share one set
        inputs.append(x)
        w_in, b_in = lp["in"]
        # (m, 3d): q | k | v, each (heads, hd), copied into head-major blocks (3, b * heads,
        # t, hd): contiguous batched products
        blocks = sv["blocks"]
        if ws.fused:
            kn = ws.kernels
            lt = p.transposed[i]
            qkv = torch.mm(x, lt["in"], out=ws.qkv)
            kn["bias_to_blocks"](
                qkv.numpy().reshape(b, t, 3, h, hd),
                b_in.detach().numpy().reshape(3, h, hd),
                blocks.numpy().reshape(3, b, h, t, hd),
            )
        else:
            qkv = torch.mm(x, w_in.t(), out=ws.qkv)
            torch.add(
                qkv.view(b, t, 3, h, hd).permute(2, 0, 3, 1, 4),
                b_in.view(3, 1, h, 1, hd),
                out=blocks.view(3, b, h, t, hd),
            )
        q, k, v = blocks[0], blocks[1], blocks[2]
        att = sv["att"]
        torch.baddbmm(att, q, k.transpose(1, 2), beta=0.0, alpha=scale, out=att)
        if _softmax_(att, ws.rs) is None:
            torch.baddbmm(att, q, k.transpose(1, 2), beta=0.0, alpha=scale, out=att)
            aten._softmax.out(att.clone(), -1, False, out=att)
        torch.bmm(att, v, out=ws.o)  # (b * heads, t, hd)
        a = sv["a"]
        if ws.kernels is not None:
            ws.kernels["swap12"](ws.o.numpy().reshape(b, h, t, hd), a.numpy().reshape(b, t, h, hd))
        else:
            a.view(b, t, h, hd).copy_(ws.o.view(b, h, t, hd).transpose(1, 2))
        w_o, b_o = lp["out"]
        if ws.fused:
            r1 = torch.mm(a, lt["out"], out=sv["r1"])
            kn["bias_residual_"](r1.numpy(), b_o.detach().numpy(), x.numpy())
        else:
            r1 = torch.addmm(b_o, a, w_o.t(), out=sv["r1"]).add_(x)
        g1, c1, eps1 = lp["ln1"]
        # (the `.out` overloads of the LayerNorm kernels compute into new tensors and copy)
        y1, sv["mean1"], sv["rstd1"] = aten.native_layer_norm(r1, (d,), g1, c1, eps1)
        sv["y1"] = y1
        w1, b1 = lp["ff1"]
        if ws.fused:
            f1 = torch.mm(y1, lt["ff1"], out=sv["f1"])
            kn["bias_relu_"](f1.numpy(), b1.detach().numpy())
        else:
            f1 = torch.addmm(b1, y1, w1.t(), out=sv["f1"]).relu_()
        w2, b2 = lp["ff2"]
        if ws.fused:
            r2 = torch.mm(f1, lt["ff2"], out=sv["r2"])
            kn["bias_residual_"](r2.numpy(), b2.detach().numpy(), y1.numpy())
        else:
            r2 = torch.addmm(b2, f1, w2.t(), out=sv["r2"]).add_(y1)
        g2, c2, eps2 = lp["ln2"]
        y2, sv["mean2"], sv["rstd2"] = aten.native_layer_norm(r2, (d,), g2, c2, eps2)
        x = y2
    return x, inputs


def tx_predict(p: TxParams, tokens, chunk: int = 256, threads: int = 1):
    """`GlobalTx(tokens)` (B, 25) for tokens (B, 25, 9), by the written-out forward (float32 on the
    CPU: validation), `chunk` samples at a time (bounded buffers). `threads` > 1 hands the chunks
    out in turn to that many threads of one torch thread each (as `tx_backward`'s split); each
    chunk is computed the same way on any thread, so the result does not depend on `threads`."""
    from morphdistill.controllers.models import ACTION_OFFSET

    def run(k: int) -> None:
        for c in range(k, len(out), threads):
            part = tokens[c * chunk : (c + 1) * chunk]
            b, t, _ = part.shape
            key = ("eval", k, b)
            ws = p.ws.get(key)
            if ws is None or ws.key != (b, t, part.dtype, part.device):
                ws = p.ws[key] = _Workspace(p, b, t, part, layers=1)
            with torch.no_grad():  # (per thread)
                x, _ = _forward(p, ws, part, keep=False)
                wh, bh = p.head
                out[c] = torch.addmm(bh, x, wh.t()).view(b, t).sigmoid_().add_(ACTION_OFFSET)

    with torch.no_grad():
        p.refresh()
        out = [None] * -(-len(tokens) // chunk)
        threads = max(1, min(int(threads), len(out)))
        if threads == 1:
            run(0)
        else:
            jobs = [_pool(p, threads).submit(run, k) for k in range(1, threads)]
            before = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                run(0)
                for job in jobs:
                    job.result()
            finally:
                torch.set_num_threads(before)
        return torch.cat(out) if len(out) != 1 else out[0]


def _layer_norm_backward(dy, lp, sv, which: str, d: int, put):
    """LayerNorm `ln{which}` of a layer: its input's gradient from its output's, the weight and
    bias gradients handed to `put` (from the input r{which}, mean{which}, rstd{which} saved by the
    forward)."""
    g, c, _ = lp["ln" + which]
    dr, dg, dc = torch.ops.aten.native_layer_norm_backward(
        dy, sv["r" + which], (d,), sv["mean" + which], sv["rstd" + which], g, c, (True, True, True)
    )
    put(g, dg)
    put(c, dc)
    return dr


def _pass(p: TxParams, part: int, tokens, y, mask, norm):
    """Forward and backward of the rows `tokens` (b, 25, 9) of a batch: returns their share of
    the loss (squared errors, masked, over `norm`: the whole batch's element count or mask sum)
    and writes their gradient into the parameters' `.grad` (`part` 0) or into the workspace of
    `part` (added by `tx_backward`)."""
    from morphdistill.controllers.models import ACTION_OFFSET

    aten = torch.ops.aten
    with torch.no_grad():
        b, t, _ = tokens.shape
        d, h = p.d, p.heads
        hd = d // h
        m = b * t
        scale = 1.0 / math.sqrt(hd)
        ws = p.ws.get(part)
        if ws is None or ws.key != (b, t, tokens.dtype, tokens.device):
            ws = p.ws[part] = _Workspace(p, b, t, tokens)
        if part == 0:
            gbuf, put = _grad, _set_grad
        else:
            gbuf, put = ws.grad, ws.grads.__setitem__
        we, be = p.embed
        tok = tokens.reshape(m, -1)
        x, inputs = _forward(p, ws, tokens, keep=True)
        wh, bh = p.head
        z = torch.addmm(bh, x, wh.t()).view(b, t)
        act = z.sigmoid_()
        err = act.add(ACTION_OFFSET).sub_(y)
        if mask is not None:
            err.mul_(mask)  # mask is 0 / 1: (err * mask)^2 is err^2 * mask
        loss = err.square().sum().div_(norm)
        g = err.mul_(2.0).div_(norm)
        gz = aten.sigmoid_backward(g, act).view(m, 1)
        torch.mm(gz.t(), x, out=gbuf(wh))
        torch.sum(gz, 0, out=gbuf(bh))
        dx = torch.mm(gz, wh, out=ws.dx)  # (m, d)
        for i in reversed(range(len(p.layers))):
            lp, sv, x = p.layers[i], ws.saved[i], inputs[i]
            dr2 = _layer_norm_backward(dx, lp, sv, "2", d, put)
            w2, b2 = lp["ff2"]
            f1 = sv["f1"]
            torch.mm(dr2.t(), f1, out=gbuf(w2))
            torch.mv(dr2.t(), ws.ones, out=gbuf(b2))
            df1 = torch.mm(dr2, w2, out=ws.df1)
            w1, b1 = lp["ff1"]
            if ws.fused:  # the ReLU's mask and the bias gradient (column sums) in one pass
                ws.kernels["relu_backward_"](
                    df1.numpy(), f1.numpy(), gbuf(b1).numpy(), ws.colsum.numpy()
                )
            else:
                aten.threshold_backward.grad_input(df1, f1, 0.0, grad_input=df1)
                torch.mv(df1.t(), ws.ones, out=gbuf(b1))
            torch.mm(df1.t(), sv["y1"], out=gbuf(w1))
            dy1 = torch.addmm(dr2, df1, w1, out=dr2)
            dr1 = _layer_norm_backward(dy1, lp, sv, "1", d, put)
            w_o, b_o = lp["out"]
            torch.mm(dr1.t(), sv["a"], out=gbuf(w_o))
            torch.mv(dr1.t(), ws.ones, out=gbuf(b_o))
            da = torch.mm(dr1, w_o, out=ws.da)  # (m, d)
            do = ws.do
            if ws.kernels is not None:
                rows, heads = da.numpy().reshape(b, t, h, hd), do.numpy().reshape(b, h, t, hd)
                ws.kernels["swap12"](rows, heads)
            else:
                do.view(b, h, t, hd).copy_(da.view(b, t, h, hd).transpose(1, 2))
            blocks, att, dblocks = sv["blocks"], sv["att"], ws.dblocks
            q, k, v = blocks[0], blocks[1], blocks[2]
            torch.bmm(att.transpose(1, 2), do, out=dblocks[2])  # dV
            datt = torch.bmm(do, v.transpose(1, 2), out=ws.datt)
            ds = aten._softmax_backward_data.out(datt, att, -1, att.dtype, grad_input=ws.ds)
            torch.baddbmm(dblocks[0], ds, k, beta=0.0, alpha=scale, out=dblocks[0])  # dQ
            torch.baddbmm(dblocks[1], ds.transpose(1, 2), q, beta=0.0, alpha=scale, out=dblocks[1])
            dqkv = ws.dqkv
            if ws.kernels is not None:
                ws.kernels["from_blocks"](
                    dblocks.numpy().reshape(3, b, h, t, hd), dqkv.numpy().reshape(b, t, 3, h, hd)
                )
            else:
                dqkv.view(b, t, 3, h, hd).copy_(dblocks.view(3, b, h, t, hd).permute(1, 3, 0, 2, 4))
            w_in, b_in = lp["in"]
            torch.mm(dqkv.t(), x, out=gbuf(w_in))
            gb_in = torch.mv(dqkv.t(), ws.ones, out=gbuf(b_in))
            if i == 0:
                break  # the first layer's input gradient is needed only for the embedding's
            w_in_ = p.transposed[i]["in"].t() if ws.fused else w_in  # the same values, faster
            dx = torch.addmm(dr1, dqkv, w_in_, out=dr1)
        # embedding: de = sqrt(d) (dr1 + dqkv w_in), so de^T tok = sqrt(d) (dr1^T tok +
        # w_in^T (dqkv^T tok)): products with 9 columns instead of (m, 3d) x (3d, d)
        gwe = torch.mm(dr1.t(), tok, out=gbuf(we))
        gwe.addmm_(w_in.t(), torch.mm(dqkv.t(), tok)).mul_(math.sqrt(d))
        gbe = torch.mv(dr1.t(), ws.ones, out=gbuf(be))
        gbe.addmv_(w_in.t(), gb_in).mul_(math.sqrt(d))
    return loss


def _pool(p: TxParams, threads: int):
    """The `threads - 1` helper threads of `p` (one torch thread each), created on first use."""
    if p.pool is None or p.pool_size != threads:
        from concurrent.futures import ThreadPoolExecutor

        one = {"initializer": torch.set_num_threads, "initargs": (1,)}
        p.pool, p.pool_size = ThreadPoolExecutor(threads - 1, **one), threads
    return p.pool


def tx_backward(p: TxParams, tokens, y, mask=None, threads: int = 1):
    """Loss of `GlobalTx(tokens)` (tokens (B, 25, 9)) against `y` (B, 25): the mean over every
    element, or with `mask` (B, 25, 0 / 1) the masked sum over the mask's sum, as
    `train._Batches.loss`. Its gradient is written to each parameter's `.grad`.

    `threads` > 1 splits the batch into that many row blocks, stepped at once on as many threads
    (one torch thread each; torch releases the GIL inside its ops) and their gradients added: one
    hand-off per step instead of OpenMP's at every op. The caller keeps torch at one thread."""
    with torch.no_grad():
        norm = y.numel() if mask is None else mask.sum().clamp_min(1.0)
        p.refresh()
        threads = max(1, min(int(threads), len(tokens)))
        if threads == 1:
            return _pass(p, 0, tokens, y, mask, norm)
        pool = _pool(p, threads)
        parts = [torch.tensor_split(a, threads) if a is not None else [None] * threads
                 for a in (tokens, y, mask)]  # fmt: skip
        jobs = [
            pool.submit(_pass, p, k, parts[0][k], parts[1][k], parts[2][k], norm)
            for k in range(1, threads)
        ]
        loss = _pass(p, 0, parts[0][0], parts[1][0], parts[2][0], norm)
        params = [q for q in p.model.parameters()]
        for k, job in enumerate(jobs, start=1):
            loss = loss + job.result()
            torch._foreach_add_([q.grad for q in params], [p.ws[k].grads[q] for q in params])
    return loss
