#!/usr/bin/env python3
"""Seeds for the cdr_decode fuzz target: the first two CDR payloads of each topic of each sample bag
in bags/, one file each, in corpus/cdr_decode. Run from msgs/fuzz with the project's venv:
../../.venv/bin/python cdr_seeds.py"""

from pathlib import Path

from mcap.reader import make_reader

bags = Path(__file__).resolve().parents[2] / "bags"
out = Path("corpus/cdr_decode")
out.mkdir(parents=True, exist_ok=True)
for bag in sorted(bags.glob("*.mcap")):
    seen = {}
    with open(bag, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            n = seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if n <= 2:
                (out / f"{bag.stem}_{channel.topic.strip('/').replace('/', '_')}_{n}").write_bytes(message.data)
print(f"{len(list(out.iterdir()))} seeds in {out}")
