class OnlyReset:
    def reset(self, n, info):
        pass
