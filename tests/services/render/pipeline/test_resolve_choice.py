"""The compute path's choice of resolve: tiled until the tiles are measured to cover at least
half the image, then fullscreen with a tiled probe every PROBE_EVERY frames; queries read late."""

from services.render.pipeline.resolve_choice import LAG, ResolveChoice


class Counted:
    """An occlusion query's result, as moderngl's Query gives it."""

    def __init__(self, samples):
        self.samples = samples


def test_tiles_until_a_measurement_says_they_cover_half_the_image():
    c = ResolveChoice(tiled_below=0.5, probe_every=3)
    modes = []
    for _ in range(LAG + 1):
        modes.append(c.tiled())
        c.frame_done(Counted(60), 100)
    assert modes == [True] * (LAG + 1) and c.covered == 0.6  # read LAG frames late
    modes = []
    for _ in range(8):
        tiled = c.tiled()
        modes.append(tiled)
        c.frame_done(Counted(60) if tiled else None, 100)
    assert modes == [False, False, False, True, False, False, False, True]  # a probe every 3 frames


def test_a_sparse_view_stays_tiled_and_a_view_that_thins_out_goes_back():
    c = ResolveChoice(tiled_below=0.5, probe_every=2)
    c.record(80, 100)
    assert not c.tiled()
    c.frame_done(None, 100)
    c.frame_done(None, 100)
    assert c.tiled()  # the probe
    for _ in range(LAG + 1):
        c.frame_done(Counted(10), 100)
    assert c.covered == 0.1 and all(c.tiled() for _ in range(5))
