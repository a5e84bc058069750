"""Dump openpifpaf 0.13.11's published checkpoints (``openpifpaf.CHECKPOINT_URLS`` with every
plugin registered) to ``reference/fixtures/checkpoint_urls.json``, for pifpaf's
``zoo::PUBLISHED`` (``crates/pifpaf-nn/src/zoo.rs``).

    /root/.cache/pifpaf-reference/bin/python reference/checkpoint_urls_fixture.py
"""

import json
import pathlib

import openpifpaf

OUT = pathlib.Path(__file__).resolve().parent / 'fixtures' / 'checkpoint_urls.json'


def main():
    openpifpaf.plugin.register()
    urls = {name: url for name, url in sorted(openpifpaf.CHECKPOINT_URLS.items())
            if isinstance(url, str) and url.startswith('http')}
    OUT.write_text(json.dumps(urls, indent=1) + '\n', encoding='utf8')
    print('wrote', OUT, len(urls), 'checkpoints')


if __name__ == '__main__':
    main()
