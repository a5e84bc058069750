"""Write pifpaf's COCO-WholeBody constants from openpifpaf 0.13.11's own.

Writes ``crates/pifpaf/src/metadata/wholebody/constants.rs``: the 133 keypoint names, the
skeleton (0-based), the OKS sigmas, the score weights, the horizontal-flip pairs, the upright
pose and the local-centrality training weights of ``openpifpaf.plugins.wholebody.constants``,
as Rust data. ``tests/it/metadata_parity.rs`` checks the result against the head metas the
``wholebody`` data module builds (``reference/metas_fixture.py``).

Run from the repository root with the reference environment's Python:

    /root/.cache/pifpaf-reference/bin/python reference/wholebody_constants.py
    rustfmt --edition 2024 crates/pifpaf/src/metadata/wholebody/constants.rs
"""

import pathlib

import numpy as np
from openpifpaf.plugins.wholebody import constants as c

OUT = (pathlib.Path(__file__).resolve().parent.parent
       / 'crates' / 'pifpaf' / 'src' / 'metadata' / 'wholebody' / 'constants.rs')


def f32(value):
    """The shortest decimal that reads back as the same f32 (the value Rust stores)."""
    text = str(np.float32(value))
    return text if ('.' in text or 'e' in text) else text + '.0'


def main():
    keypoints = list(c.WHOLEBODY_KEYPOINTS)
    assert len(keypoints) == 133
    lines = [
        '//! COCO-WholeBody constants, written by `reference/wholebody_constants.py` from openpifpaf',
        '//! 0.13.11\'s `plugins/wholebody/constants.py`. Do not edit by hand.',
        '',
        'use super::super::Connection;',
        '',
        '/// The 133 keypoints: body (17, COCO\'s), feet (6), face (68), left hand (21), right hand (21).',
        'pub(super) const KEYPOINTS: &[&str] = &[',
        *[f'    "{k}",' for k in keypoints],
        '];',
        '',
        '/// `WHOLEBODY_SKELETON`, 0-based.',
        'pub(super) const SKELETON: &[Connection] = &[',
        *[f'    ({a - 1}, {b - 1}),' for a, b in c.WHOLEBODY_SKELETON],
        '];',
        '',
        '/// `WHOLEBODY_SIGMAS`: COCO-WholeBody\'s OKS sigmas, body, foot, face, hands.',
        'pub(super) const SIGMAS: &[f32] = &[',
        *[f'    {f32(s)},' for s in c.WHOLEBODY_SIGMAS],
        '];',
        '',
        '/// `WHOLEBODY_SCORE_WEIGHTS`.',
        'pub(super) const SCORE_WEIGHTS: &[f32] = &[',
        *[f'    {f32(s)},' for s in c.WHOLEBODY_SCORE_WEIGHTS],
        '];',
        '',
        '/// `HFLIP`, both directions.',
        'pub(super) const HFLIP: &[(&str, &str)] = &[',
        *[f'    ("{a}", "{b}"),' for a, b in c.HFLIP.items()],
        '];',
        '',
        '/// `WHOLEBODY_STANDING_POSE`.',
        'pub(super) const UPRIGHT_POSE: &[[f32; 3]] = &[',
        *[f'    [{f32(x)}, {f32(y)}, {f32(z)}],' for x, y, z in c.WHOLEBODY_STANDING_POSE],
        '];',
        '',
        '/// `training_weights_local_centrality` (`--wholebody-apply-local-centrality-weights`).',
        'pub(super) const LOCAL_CENTRALITY_WEIGHTS: &[f32] = &[',
        *[f'    {f32(w)},' for w in c.training_weights_local_centrality],
        '];',
        '',
    ]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text('\n'.join(lines), encoding='utf8')
    print('wrote', OUT)


if __name__ == '__main__':
    main()
