"""Study analysis (trial logs -> models -> tables and figures) and rope calibration.

Imports nothing from perception, assist, io or online: it reads trial logs and
replay summaries as data.
"""
