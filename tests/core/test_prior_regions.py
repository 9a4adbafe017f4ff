"""A prior's regions on a reference that lacks them (what Regions from Prior gives a bare mesh)."""

import numpy as np
import pytest

from facemorph_addon.geometry.mesh import triangulate
from facemorph_addon.prior import TransferError, load_prior, prior_reference, transfer_regions
from facemorph_addon.registration import Reference
from facemorph_addon.synthetic.remesh import sqrt3_remesh


@pytest.fixture(scope="module")
def prior():
    return load_prior("ict")


def test_the_prior_s_own_mesh_takes_exactly_its_regions(prior):
    taken = transfer_regions(prior, prior_reference(prior), units="mm")
    assert set(taken.regions) == set(prior.region_masks) and taken.matched.all()
    for name, mask in prior.region_masks.items():
        np.testing.assert_array_equal(taken.regions[name], mask)


def test_regions_the_reference_has_are_not_taken(prior):
    own_face = np.zeros(prior.n_vertices, dtype=bool)
    taken = transfer_regions(prior, prior_reference(prior), units="mm", regions={"face": own_face})
    assert set(taken.regions) == set(prior.region_masks) - {"face"}


def test_a_remeshed_copy_takes_the_regions_of_its_vertices_triangles(prior):
    vertices, faces, triangle, barycentric = sqrt3_remesh(prior.identity.mean.reshape(-1, 3), prior.faces)
    reference = Reference.from_mesh(vertices, faces, dict(prior.landmarks), name="remeshed ICT face")
    taken = transfer_regions(prior, reference, units="mm")
    corners = triangulate(prior.faces)[triangle]
    for name, mask in prior.region_masks.items():
        expected = np.sum(barycentric * mask[corners], axis=1) > 0.5
        agreement = np.mean(taken.regions[name] == expected)
        assert agreement > 0.999, name


def test_landmarks_the_prior_does_not_know_are_refused(prior):
    reference = prior_reference(prior)
    renamed = Reference.from_mesh(reference.vertices, reference.faces,
                                  {f"my_{name}": index for name, index in reference.landmarks.items()},
                                  name="renamed")
    with pytest.raises(TransferError, match="match the prior's names"):
        transfer_regions(prior, renamed, units="mm")
