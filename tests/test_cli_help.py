"""Every subcommand's --help ends with an example of it."""

from __future__ import annotations

from binsight.cli.main import build_parser


def test_every_subcommand_has_an_example_of_itself_in_its_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, sp in sub.choices.items():
        help_text = sp.format_help()
        assert "example: binsight " + name in " ".join(help_text.split()), name
