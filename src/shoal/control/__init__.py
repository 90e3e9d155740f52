"""The loop's control side: the SC saturation function, observers (ESO, HGO), controllers
(backstepping) and user plug-ins.
"""
