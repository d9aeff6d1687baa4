"""Dense matching features of both views, tiled, into buffers allocated once.

The multi-scale network is fully convolutional, so a tile of rows computes the same
features as the whole image wherever the tile reaches ``halo`` rows beyond the rows kept
(the halo is at least the network's receptive radius). Tiles are full-width row windows
of one fixed shape (ORT keeps its memory flat only for fixed shapes), placed inside the
image: a window at the top or bottom edge sees the image border exactly as the whole
image does, so tiled equals untiled to float rounding (tests: 1e-4). Window starts are
multiples of the coarsest pooling stride so every tile shares the whole image's pooling
grid; the image is padded (edge replicated) to a multiple of that stride.

Each view is one ``run`` per window (batch 1: half the peak of a batch of 2, same
work). Input and output buffers are bound to the session once (IO binding, one per
view), and the features are written into ``features`` float32 (2, F, H, W), channels
first, as ``edge.stereo``'s cost kernel reads them. ORT writes straight into that buffer
(no second feature-sized output buffer: 39 MB at 640x480x16) when one window covers the
frame, and a target window's tile is written there too, then packed in place
(``_pack_in_place``) to the (F, rows, cols) the matcher reads.
"""

from __future__ import annotations

import math

import numpy as np
import onnxruntime as ort

from edge.core.errors import ModelError, ShapeMismatchError
from edge.core.memory import commit
from edge.infer.session import ModelFile, SessionConfig, make_session

# a target window's tile is one of these fractions of the frame in rows and in columns (at
# most 256 fixed shapes: sixteenths waste <= 1/16 of the frame's side; quarters wasted up to
# half the crop). With ORT's memory pattern off (edge.infer.session) a smaller shape reuses
# the arena the largest one planned: 200 random crops over 256 shapes grew RSS by 1 MB.
TILE_FRACTIONS = tuple((i + 1) / 16 for i in range(16))


def receptive_radius(arch: dict[str, object]) -> int:
    """Radius (px, full scale) of the pixels that reach one output of an MSNet described by
    its card's ``architecture``: the local normalisation reaches 2 * (norm // 2) (mean, then
    the variance around it); the branch at scale s (stride 2^s) reaches 2^s (depth + 2)
    (depth 3x3 convolutions, the pooling cell and the bilinear up-sampling). Cards without
    ``depth``/``norm`` fall back to their ``receptive_field_px`` bound."""
    if "depth" not in arch or "norm" not in arch:
        return int(arch["receptive_field_px"])  # type: ignore[call-overload]
    scales, depth, norm = (int(arch[k]) for k in ("scales", "depth", "norm"))  # type: ignore[call-overload]
    return 2 * (norm // 2) + max(2**s * (depth + 2) for s in range(scales))


def plan_windows(height: int, win: int, halo: int, align: int) -> list[tuple[int, int, int]]:
    """(start, y0, y1) per window of ``win`` rows: rows y0..y1-1 are kept from the window
    starting at ``start``; every kept row has ``halo`` rows of context inside the window
    or lies within ``halo`` of the image edge. ``height`` and ``win`` are multiples of
    ``align``."""
    if win >= height:
        return [(0, 0, height)]
    if win <= 2 * halo:
        raise ValueError(f"window of {win} rows leaves nothing inside a halo of {halo}")
    out = []
    y0 = 0
    while y0 < height:
        start = min(max(y0 - halo, 0), height - win) // align * align
        end = start + win
        y1 = height if end >= height else end - halo
        out.append((start, y0, y1))
        y0 = y1
    return out


def _pack_in_place(
    buf: np.ndarray,
    F: int,
    tile: tuple[int, int],
    oy: int,
    ox: int,
    h: int,
    w: int,
    scratch: np.ndarray,
) -> np.ndarray:
    """Rows oy..oy+h-1, columns ox..ox+w-1 of the (F, tr, tc) array at the start of the flat
    ``buf`` -> (F, h, w) at its start, in place; returns that view. Channel f lands at or
    before where it was read and ahead of every later channel's source, so channels go in
    order; one that overlaps its own source passes through ``scratch`` (float32 >= tr * tc),
    where numpy would allocate a copy of it."""
    tr, tc = tile
    for f in range(F):
        src = buf[f * tr * tc : (f + 1) * tr * tc].reshape(tr, tc)[oy : oy + h, ox : ox + w]
        dst = buf[f * h * w : (f + 1) * h * w].reshape(h, w)
        if (f + 1) * h * w > f * tr * tc + oy * tc + ox:  # the two overlap
            tmp = scratch[: h * w].reshape(h, w)
            np.copyto(tmp, src)
            np.copyto(dst, tmp)
        else:
            np.copyto(dst, src)
    return buf[: F * h * w].reshape(F, h, w)


class FeatureExtractor:
    """Features of a rectified pair of fixed ``shape`` (H, W) with a verified model.

    tile_rows: at most this many rows kept per window (the window adds the halo above and
    below; the fewest windows that allows, rows shared evenly); None or >= H runs the whole
    image at once. ``features`` is (2, F, H, W): left, right.
    """

    def __init__(
        self,
        model: ModelFile,
        shape: tuple[int, int],
        tile_rows: int | None,
        config: SessionConfig | None = None,
        halo: int | None = None,
    ) -> None:
        H, W = int(shape[0]), int(shape[1])
        if H < 1 or W < 1:
            raise ValueError(f"shape must be positive, got {shape}")
        arch = model.card.get("architecture", {})
        try:
            self.feature_dim = int(arch["feat"])
            scales = int(arch["scales"])
            rf = receptive_radius(arch)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(
                str(model.path), "card lacks architecture feat/scales/depth/norm"
            ) from exc
        self.align = 2 ** (scales - 1)
        self.halo = int(halo if halo is not None else math.ceil(rf / self.align) * self.align)
        self.shape = (H, W)
        a = self.align
        self._H, self._W = -(-H // a) * a, -(-W // a) * a
        # As few windows as tile_rows allows, then the rows shared out evenly: a fixed
        # tile_rows + 2 * halo window would leave the last one mostly halo and repeat work
        # (480 rows at tile_rows 400, halo 10: 2 x 424 rows computed instead of 2 x 260).
        n = 1 if tile_rows is None else -(-self._H // max(int(tile_rows), 1))
        rows = -(-self._H // n) + (2 * self.halo if n > 1 else 0)
        self.win = min(-(-rows // a) * a, self._H)
        self.windows = plan_windows(self._H, self.win, self.halo, a)
        self.session = make_session(model, config)
        self.model = model
        F = self.feature_dim
        self._in = np.zeros((2, 1, self.win, self._W), np.float32)
        # one buffer per view holds the features (F, H, W) and any tile's output (F, r, c)
        self._store = np.zeros((2, F * max(H * W, self.win * self._W)), np.float32)
        self.features = self._store[:, : F * H * W].reshape(2, F, H, W)
        self._scratch = np.zeros(self.win * self._W, np.float32)  # one channel of a tile
        # the whole frame in several windows, or padded, needs its own output tile
        self._direct = len(self.windows) == 1 and (self.win, self._W) == (H, W)
        self._out = (
            self._store if self._direct else np.zeros((2, F * self.win * self._W), np.float32)
        )
        # a window's tile is packed at the front of these: resident now (edge.core.memory)
        commit(self._in, self._store, self._scratch, self._out)
        inp = self.session.get_inputs()[0].name
        outp = self.session.get_outputs()[0].name
        self.windows_run = 0  # windows computed in the last call
        self._io = [self._bind(inp, outp, v, (self.win, self._W), self._out) for v in range(2)]
        # target windows (``crop``): fixed tile shapes (TILE_FRACTIONS), each bound once to
        # packed views of the same buffers
        tr = sorted({min(self.win, -(-int(self._H * f) // a) * a) for f in TILE_FRACTIONS})
        tc = sorted({min(self._W, -(-int(self._W * f) // a) * a) for f in TILE_FRACTIONS})
        self.tile_shapes = [(r, c) for r in tr for c in tc]
        self._tiles = {
            t: [self._bind(inp, outp, v, t, self._store) for v in range(2)]
            for t in self.tile_shapes
        }

    def _bind(
        self, inp: str, outp: str, view: int, tile: tuple[int, int], out: np.ndarray
    ) -> ort.IOBinding:
        """An IO binding of view ``view`` for a (rows, cols) tile: packed views of _in and of
        ``out`` (the store, or the whole frame's own output tiles)."""
        r, c = tile
        F = self.feature_dim
        x = self._in[view].reshape(-1)[: r * c].reshape(1, 1, r, c)
        y = out[view][: F * r * c].reshape(1, F, r, c)
        io = self.session.io_binding()
        io.bind_ortvalue_input(inp, ort.OrtValue.ortvalue_from_numpy(x))
        io.bind_ortvalue_output(outp, ort.OrtValue.ortvalue_from_numpy(y))
        return io

    def warm_up(self) -> None:
        """Run the largest tile once, so ORT's arena is sized at start-up for every tile (a
        smaller shape is carved out of it: a window of any size allocates nothing new)."""
        self._in.fill(0.5)
        big = max(self.tile_shapes, key=lambda t: t[0] * t[1])
        for io in self._tiles[big]:
            self.session.run_with_iobinding(io)

    def tile_for(self, rows: int, cols: int) -> tuple[int, int] | None:
        """The smallest fixed tile that holds a (rows, cols) crop at an aligned start, or None
        when none does (a crop taller than the row tile: run the whole frame)."""
        a = self.align
        need_r, need_c = rows + a - 1, cols + a - 1  # the start is rounded down to the grid
        fits = [
            t
            for t in self.tile_shapes
            if t[0] >= min(need_r, self._H) and t[1] >= min(need_c, self._W)
        ]
        return min(fits, key=lambda t: t[0] * t[1]) if fits else None

    def crop(
        self, left: np.ndarray, right: np.ndarray, y0: int, y1: int, x0: int, x1: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Features of rows y0..y1-1, columns x0..x1-1 only: (left, right) float32 (F, rows,
        cols), C-contiguous views packed into ``features`` (valid until the next call).

        The crop runs in the smallest fixed tile that holds it (``tile_for``), placed on
        the pooling grid and inside the image; features equal the whole image's wherever
        the crop's pixel is ``halo`` inside the tile or the image edge (the caller grows
        its crop by the halo)."""
        H, W = self.shape
        if not (0 <= y0 < y1 <= H and 0 <= x0 < x1 <= W):
            raise ValueError(f"crop rows {y0}..{y1}, columns {x0}..{x1} outside {self.shape}")
        tile = self.tile_for(y1 - y0, x1 - x0)
        if tile is None:
            raise ValueError(f"a {y1 - y0}-row crop exceeds the {self.win}-row tile")
        tr, tc = tile
        a = self.align
        ty = min(y0 // a * a, self._H - tr)
        tx = min(x0 // a * a, self._W - tc)
        F = self.feature_dim
        h, w = y1 - y0, x1 - x0
        out = []
        for v, img in enumerate((left, right)):
            self._fill_tile(v, img, ty, tx, tr, tc)
        for io in self._tiles[tile]:
            self.session.run_with_iobinding(io)
        for v in range(2):
            out.append(
                _pack_in_place(self._store[v], F, tile, y0 - ty, x0 - tx, h, w, self._scratch)
            )
        self.windows_run = 1
        return out[0], out[1]

    def _fill_tile(self, view: int, img: np.ndarray, ty: int, tx: int, tr: int, tc: int) -> None:
        """The tile's input: rows ty.., columns tx.. of the image / 255, the last row and
        column repeated where the tile passes the (aligned) image's end."""
        H, W = self.shape
        dst = self._in[view].reshape(-1)[: tr * tc].reshape(tr, tc)
        nr, nc = min(tr, H - ty), min(tc, W - tx)
        np.multiply(img[ty : ty + nr, tx : tx + nc], np.float32(1 / 255), out=dst[:nr, :nc])
        if nr < tr:
            dst[nr:, :nc] = dst[nr - 1, :nc]
        if nc < tc:
            dst[:, nc:] = dst[:, nc - 1 : nc]

    @property
    def buffer_bytes(self) -> int:
        own_out = 0 if self._direct else self._out.nbytes
        return self._in.nbytes + self._store.nbytes + own_out + self._scratch.nbytes

    def _fill(self, view: int, img: np.ndarray, start: int) -> None:
        H, W = self.shape
        dst = self._in[view, 0]
        n = max(0, min(self.win, H - start))  # image rows inside this window
        np.multiply(img[start : start + n], np.float32(1 / 255), out=dst[:n, :W])
        if n < self.win:  # bottom padding: the last image row repeated
            dst[n:, :W] = dst[n - 1, :W]
        if W < self._W:
            dst[:, W:] = dst[:, W - 1 : W]

    def __call__(
        self, left: np.ndarray, right: np.ndarray, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Grey uint8 (H, W) views -> (left, right) features, views of ``features``.

        ``rows``: bool (H,), the rows whose features are needed (the rows of the target
        when the search is limited to it); windows that keep none of them are skipped, and
        their rows keep the features of an earlier frame (never read: no disparity range).
        """
        for name, img in (("left", left), ("right", right)):
            if img.shape != self.shape or img.dtype != np.uint8:
                raise ShapeMismatchError(
                    f"{name} image ({img.dtype}) vs the extractor's", img.shape, self.shape
                )
        H, W = self.shape
        if rows is not None and rows.shape != (H,):
            raise ValueError(f"rows must be bool ({H},), got {rows.shape}")
        self.windows_run = 0
        for start, y0, y1 in self.windows:
            if rows is not None and not rows[y0 : min(y1, H)].any():
                continue
            self.windows_run += 1
            self._fill(0, left, start)
            self._fill(1, right, start)
            for io in self._io:
                self.session.run_with_iobinding(io)
            if self._direct:
                continue  # ORT wrote the features in place
            k0, k1 = y0 - start, min(y1, H) - start
            if k1 > k0:
                out = self._out[:, : self.feature_dim * self.win * self._W]
                tiles = out.reshape(2, self.feature_dim, self.win, self._W)
                self.features[:, :, y0 : min(y1, H), :] = tiles[:, :, k0:k1, :W]
        return self.features[0], self.features[1]
