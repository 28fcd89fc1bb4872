"""hrljax.run.host: the versions and CPU a summary records, from a hand-written cpuinfo."""

from __future__ import annotations

import textwrap

import jax

from hrljax.run import host

X86 = textwrap.dedent("""\
    processor\t: 0
    model name\t: Some Xeon(R) CPU @ 2.10GHz
    flags\t\t: fpu sse sse2 sse4_2 avx avx2 fma
    processor\t: 1
    model name\t: Another CPU
    flags\t\t: fpu avx512f
    """)
ARM = "processor : 0\nFeatures : fp asimd evtstrm\n"


def test_versions_name_installed_packages_only():
  assert host.versions(("jax", "no-such-distribution")) == {"jax": jax.__version__}


def test_cpu_reads_the_first_core_and_its_widest_vector_extension(tmp_path):
  path = tmp_path / "cpuinfo"
  path.write_text(X86)
  assert host.cpu(str(path)) == {"model": "Some Xeon(R) CPU @ 2.10GHz", "simd": "avx2"}
  path.write_text(ARM)
  assert host.cpu(str(path))["simd"] == "asimd"
  assert host.cpu(str(tmp_path / "missing"))["simd"] == "-"


def test_describe_names_versions_python_and_cpu():
  d = host.describe()
  assert d["versions"]["jax"] == jax.__version__ and d["cpu_count"] >= 1
  assert set(d["cpu"]) == {"model", "simd"} and d["python"].count(".") == 2
