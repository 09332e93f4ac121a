"""No test synchronises by sleeping: every sleep in the tests says what it is (polling with a
deadline, a renewal or hold cadence, a stand-in device's own timing), so that a bare
`time.sleep` waiting for something to have happened cannot creep back in."""

import re
from pathlib import Path

TESTS = Path(__file__).parent
SLEEP = re.compile(r"\b(?:time|asyncio)\.sleep\((?!0\))")
REASONS = ("polling with a deadline", "cadence", "the hold itself", "stand-in", "source")


def test_every_sleep_says_why():
    bare = []
    for path in sorted(TESTS.rglob("*.py")):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if SLEEP.search(line) and path.name != Path(__file__).name:
                comment = line.split("#", 1)[1] if "#" in line else ""
                if not any(reason in comment for reason in REASONS):
                    bare.append(f"{path.relative_to(TESTS)}:{number}: {line.strip()}")
    assert bare == [], "sleeps that may be synchronisation:\n" + "\n".join(bare)
