class Broken:
    def step(self, t, m, r)
        return None
