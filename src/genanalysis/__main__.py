from genanalysis.cli import main

raise SystemExit(main())
