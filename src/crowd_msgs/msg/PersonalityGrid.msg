# The M representative personalities the beliefs are defined over (published once, latched).
std_msgs/Header header
Pen[] personalities     # grid[j], j = 0..M-1
string[] labels         # one per personality: a category name ("aggressive", "normal", "shy") or "" when unnamed
string prior            # how the grid was made (e.g. "kmeans-27 of the uniform ORCA-box prior, seed 0")
