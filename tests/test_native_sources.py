"""The install step's deb-src entries come from the machine's own apt sources (no archive named in the repo)."""

from cosim.foam.native import source_entries

DEB822 = """Types: deb
# a comment
URIs: http://mirror.example/debian
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: http://mirror.example/debian-security
Suites: bookworm-security
Components: main
Enabled: no

Types: deb-src
URIs: http://other.example/debian
Suites: bookworm
Components: main
"""


def test_deb822_stanzas_become_source_stanzas_with_the_same_mirror():
    out = source_entries(DEB822)
    stanzas = out.strip().split("\n\n")
    assert len(stanzas) == 1  # the disabled and the existing deb-src stanzas are not repeated
    assert stanzas[0].splitlines() == [
        "Types: deb-src", "URIs: http://mirror.example/debian", "Suites: bookworm bookworm-updates",
        "Components: main", "Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg"]


def test_one_line_entries_become_source_stanzas():
    out = source_entries("", "deb [arch=amd64 signed-by=/k.gpg] http://m.example/debian bookworm main contrib\n"
                             "# deb http://commented.example/debian bookworm main\n"
                             "deb-src http://m.example/debian bookworm main\n")
    assert out.splitlines() == ["Types: deb-src", "URIs: http://m.example/debian", "Suites: bookworm",
                                "Components: main contrib", "Signed-By: /k.gpg"]


def test_no_entries_gives_nothing():
    assert source_entries("", "") == ""
