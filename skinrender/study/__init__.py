"""The paper's perception study as a kit (McDuff & Nowara, "Warm Bodies", CHI 2021, Sec. "Experiments").

* :mod:`~skinrender.study.trials`: the experiments, their items, and the seeded, counterbalanced trial lists;
* :mod:`~skinrender.study.encode`: stimuli encoded for the browser (8-bit, TPDF-dithered, lossless VP9);
* :mod:`~skinrender.study.build`: ``skinrender study build`` (stimuli, trial lists, the answer key, the site);
* :mod:`~skinrender.study.results`: the one format of a participant's results (CSV), read and checked;
* :mod:`~skinrender.study.serve`: ``skinrender study serve`` (the site, and POSTed results saved atomically);
* :mod:`~skinrender.study.analyze`: ``skinrender study analyze`` (the paper's tests, tables and figure);
* :mod:`~skinrender.study.figures`: the bar charts of the paper's Fig. 5;
* :mod:`~skinrender.study.simulate`: simulated participants and power by simulation.

The survey itself (``web/``) is jsPsych 8 (de Leeuw 2015; de Leeuw, Gilbert & Luchterhandt 2023), vendored.
"""
