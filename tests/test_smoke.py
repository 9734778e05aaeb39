import numpy as np

import hexframe as hf


def test_thesis_case_counts():
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, layout="thesis", num=50)
    assert (frame.n_nodes, frame.n_struts) == (1152, 1657)
    lengths = hf.metrics.strut_lengths(frame)
    assert 400 <= hf.metrics.variations(lengths, 0.1) <= 460
    np.testing.assert_allclose(srf.closest_point(frame.nodes)[2], 0.0, atol=1e-6)
