"""features=combined_arms: the combined set with the arm vectors and no bone directions."""
import torch

from haul.features.combined import CombinedArmsFeatures, CombinedFeatures
from haul.features.joints import ARM_POSITION_VECTORS, POSITION_VECTORS
from haul.skeleton.models import SHARED


def test_combined_arms_is_combined_with_more_positions_and_no_directions():
    X = torch.randn(2, 7, 16, 3)
    arms = CombinedArmsFeatures()
    assert arms.n_features == 30 and [b for b, _ in arms.blocks] == ["limb_diff", "positions", "hands", "velocities"]
    ref = CombinedFeatures(positions=ARM_POSITION_VECTORS, directions=[])
    assert torch.equal(arms(X), ref(X))
    assert ARM_POSITION_VECTORS[:len(POSITION_VECTORS)] == POSITION_VECTORS
    j = SHARED.index
    out = arms(X)
    k = 10 + len(POSITION_VECTORS)  # the first extra vector: neck -> left wrist
    assert torch.allclose(out[:, :, k], X[:, :, j("wrist_l")] - X[:, :, j("neck")])


def test_combined_arms_is_a_packaged_option_the_registry_builds():
    from hydra import compose, initialize_config_module

    from haul.registry import build_registries
    from haul.schema import register_configs

    register_configs()
    with initialize_config_module(config_module="haul.config", version_base=None):
        cfg = compose(config_name="config", overrides=["+dataset=synthetic", "features=combined_arms", "encoder=fisher"])
    assert cfg.encoder.acceleration == 10.0
    f = build_registries(load_plugins=False).features.create(cfg.features, "features", device="cpu")
    assert f.n_features == 30 and torch.equal(f(torch.ones(1, 3, 16, 3)), CombinedArmsFeatures()(torch.ones(1, 3, 16, 3)))


def test_msr_action3d_brings_its_kinect_defaults_and_the_command_line_still_wins():
    """+dataset=msr_action3d composes features=combined_arms and classifier=fv_nbnn (chosen by
    leave-one-subject-out on its training subjects); the synthetic default keeps linear_svm, and
    features=/classifier= on the command line replace the dataset's choice."""
    from hydra import compose, initialize_config_module
    from haul.schema import register_configs

    register_configs()
    with initialize_config_module(config_module="haul.config", version_base=None):
        msr = compose(config_name="config", overrides=["+dataset=msr_action3d"])
        own = compose(config_name="config", overrides=["+dataset=msr_action3d", "classifier=linear_svm",
                                                       "features=combined"])
        syn = compose(config_name="config", overrides=["+dataset=synthetic"])
    assert (msr.features.name, msr.classifier.name, msr.classifier.beta) == ("combined_arms", "fv_nbnn", 0.3)
    assert (own.features.name, own.classifier.name) == ("combined", "linear_svm")
    assert (syn.features.name, syn.classifier.name) == ("combined", "linear_svm")
