"""Results for people: metric tables, the results folder, figures, the HTML report and the
animation.
"""
