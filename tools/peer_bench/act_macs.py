#!/usr/bin/env python3
"""Multiply-adds of one ACT select_action step in LeRobot's default configuration (two
480x640 cameras, ResNet18 without its head, dim 512, 4 encoder layers, feed-forward 3200,
chunk 100, decoder layer 0's self-attention precomputed), and the time they take at a given
fused multiply-add rate with direct, F(2x2, 3x3) and F(4x4, 3x3) stride-1 convolutions.

    python3 tools/peer_bench/act_macs.py [PEAK_GMAC_PER_S]   # default 46.35 (92.7 GFLOP/s)
"""

import sys

H, W, CAMS, D, FF, CHUNK, ENC = 480, 640, 2, 512, 3200, 100, 4


def conv(cin, cout, k, s, h, w):
    p = k // 2
    ho, wo = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
    return cin * cout * k * k * ho * wo, ho, wo


def resnet18(h, w):
    """(stride-1 3x3 multiply-adds, all other convolutions', output side) for one image."""
    s1 = other = 0
    x, h, w = conv(3, 64, 7, 2, h, w)
    other += x
    h, w = (h + 1) // 2, (w + 1) // 2  # max-pool 3x3 / 2
    cin = 64
    for cout, stride in [(64, 1), (128, 2), (256, 2), (512, 2)]:
        for block in range(2):
            s = stride if block == 0 else 1
            x, h2, w2 = conv(cin, cout, 3, s, h, w)
            if s == 1:
                s1 += x
            else:
                other += x
            x, _, _ = conv(cout, cout, 3, 1, h2, w2)
            s1 += x
            if s != 1 or cin != cout:
                x, _, _ = conv(cin, cout, 1, s, h, w)
                other += x
            cin, h, w = cout, h2, w2
    return s1, other, (h, w)


def main(peak):
    s1, other, (fh, fw) = resnet18(H, W)
    s1, other = s1 * CAMS, other * CAMS
    tok = fh * fw * CAMS + 2  # image tokens, latent, state
    enc = ENC * (tok * D * 4 * D + 2 * tok * D * FF + 2 * tok * tok * D)
    # Decoder layer 0: cross-attention keys and values, scores and mix, output projection,
    # feed-forward (queries and self-attention precomputed), and the image projection.
    dec = CHUNK * D * D + tok * D * 2 * D + 2 * CHUNK * tok * D + CHUNK * D * D + 2 * CHUNK * D * FF
    proj = tok * 512 * D
    g = 1e9
    print(f"tokens {tok}")
    print(f"ResNet18 stride-1 3x3      {s1 / g:6.2f} G")
    print(f"ResNet18 other convs       {other / g:6.2f} G")
    print(f"encoder                    {enc / g:6.2f} G")
    print(f"decoder + image projection {(dec + proj) / g:6.2f} G")
    transformer = enc + dec + proj
    for name, div in [("direct", 1), ("F(2x2,3x3)", 2.25), ("F(4x4,3x3)", 4)]:
        ms = (s1 / div + other + transformer) / (peak * g) * 1e3
        print(f"{name:<11} at {peak} G multiply-adds/s: {ms:5.0f} ms")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 46.35)
