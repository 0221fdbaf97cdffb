"""Shape and build tests of the architectures, and the soft training targets (run: python -m
unittest test_model)."""

import unittest

import torch

from model import USQNet, parameter_count, usqnet_resnet50, usqnet_small


class Builds(unittest.TestCase):
    def test_resnet50_sized_variant_builds_and_runs_on_224(self):
        for ms in (True, False):
            net = usqnet_resnet50(multiscale=ms).eval()
            with torch.no_grad():
                out = net(torch.randn(1, 1, 224, 224))
            self.assertEqual(tuple(out.shape), (1, 5))
            self.assertTrue(torch.isfinite(out).all())
            self.assertEqual(sum(len(s) for s in [net.body]), 16)  # 16 bottleneck blocks

    def test_small_variants_map_128_to_5_logits(self):
        for ms in (True, False):
            net = usqnet_small(multiscale=ms).eval()
            with torch.no_grad():
                out = net(torch.randn(2, 1, 128, 128))
            self.assertEqual(tuple(out.shape), (2, 5))

    def test_pooled_features_lie_on_a_sphere_of_radius_n_prime(self):
        net = USQNet(stages=(1, 1), width=8, reduce_to=8).eval()
        with torch.no_grad():
            f = net.pool(net.reduce(net.body(net.stem(torch.randn(3, 1, 64, 64)))))
        self.assertTrue(torch.allclose(f.norm(dim=1), torch.full((3,), 8.0), atol=1e-4))

    def test_multiscale_has_fewer_parameters_than_plain_at_the_same_width(self):
        self.assertLess(parameter_count(usqnet_small(True)), parameter_count(usqnet_small(False)))

    def test_the_patch_stem_reaches_the_resnet_stems_resolution(self):
        x = torch.randn(1, 1, 128, 128)
        for stem in ("resnet", "patch"):
            net = USQNet(width=20, stem=stem).eval()
            with torch.no_grad():
                self.assertEqual(tuple(net.stem(x).shape), (1, 20, 32, 32), stem)
        with self.assertRaises(ValueError):
            USQNet(stem="conv")



class SoftTargets(unittest.TestCase):
    def test_ordinal_targets_keep_the_hard_label_and_have_mean_class_1_plus_4q(self):
        from train import ordinal_targets

        q = torch.tensor([0.0, 0.1, 0.37, 0.38, 0.5, 0.85, 0.88, 1.0], dtype=torch.float64)
        t = ordinal_targets(q)
        self.assertTrue(torch.allclose(t.sum(1), torch.ones(len(q))))
        self.assertTrue((t >= 0).all())
        self.assertEqual((t.argmax(1) + 1).tolist(), [1, 1, 2, 3, 3, 4, 5, 5])
        mean_class = t @ torch.arange(1.0, 6.0)
        self.assertTrue(torch.allclose(mean_class, (1 + 4 * q).float(), atol=1e-6))


if __name__ == "__main__":
    unittest.main()
