/*---------------------------------------------------------------------------*\
  cosimExchange: a function object that lets cosim drive a running simpleFoam (OpenFOAM v1912)

  Every `holdEvery` iterations, and after every write it asked for, the run stops at the start of the
  next iteration and waits for cosim's reply to that iteration. cosim judges the monitors up to that
  iteration and answers with one line in <directory>/reply.<iteration>:

      go                 go on to the next hold
      write              write the next iteration (fields and write-time function objects), hold there
      move <file>        move the mesh points to those in <file> (a List<vector> of all points, the mesh's
                         point order), go on
      end                write the next iteration and end the run

  The run tells where it holds in <directory>/hold (the iteration index). Which iteration a reply acts
  on is fixed by the hold it answers, not by when it arrives, so a run is repeatable whatever the
  timing. A run that waits longer than `timeout` seconds for a reply ends with a fatal error.
  A relative <file> is read from the case directory.

  With `replies <file>` the run answers itself: <file> holds the replies cosim gave, one per line as
  "<iteration> <reply>" (the holds not listed went on), so a case's Allrun replays a live run without
  cosim, bit for bit.
  Listed last in `functions`, so that write-time function objects sample before the mesh moves.
\*---------------------------------------------------------------------------*/

#include "fvMeshFunctionObject.H"
#include "addToRunTimeSelectionTable.H"
#include "IFstream.H"
#include "OFstream.H"
#include "OSspecific.H"
#include "Time.H"
#include "fvMesh.H"
#include "pointField.H"
#include "clock.H"

#include <chrono>
#include <map>
#include <thread>

namespace Foam
{
namespace functionObjects
{

class cosimExchange
:
    public fvMeshFunctionObject
{
    fileName dir_;
    label holdEvery_;
    scalar timeout_;
    label holdAt_;      // the next iteration that holds besides the multiples of holdEvery
    bool replay_;       // answer from replies_ instead of waiting for cosim
    std::map<label, string> replies_;

    void readReplies(const fileName& file)
    {
        IFstream is(file);
        if (!is.good())
        {
            FatalErrorInFunction << "cannot read the replies " << file << exit(FatalError);
        }
        string line;
        while (is.good())
        {
            is.getLine(line);
            const auto gap = line.find(' ');
            if (line.empty() || gap == string::npos)
            {
                continue;
            }
            replies_[label(std::stol(line.substr(0, gap)))] = line.substr(gap + 1);
        }
    }

    fileName replyFile(const label i) const
    {
        return dir_/("reply." + Foam::name(i));
    }

    void announce(const label i) const
    {
        const fileName tmp = dir_/"hold.tmp";
        {
            OFstream os(tmp);
            os << i << endl;
        }
        Foam::mv(tmp, dir_/"hold");
    }

    string awaitReply(const label i) const
    {
        const fileName file = replyFile(i);
        const auto start = std::chrono::steady_clock::now();
        while (!Foam::isFile(file))
        {
            const std::chrono::duration<double> waited = std::chrono::steady_clock::now() - start;
            if (waited.count() > timeout_)
            {
                FatalErrorInFunction
                    << "no reply from cosim to iteration " << i << " within " << timeout_
                    << " s (" << file << ")" << exit(FatalError);
            }
            std::this_thread::sleep_for(std::chrono::microseconds(500));
        }
        IFstream is(file);
        string line;
        is.getLine(line);
        Foam::rm(file);
        return line;
    }

    void moveTo(const fileName& file)
    {
        IFstream is(file);
        if (!is.good())
        {
            FatalErrorInFunction << "cannot read points from " << file << exit(FatalError);
        }
        pointField points(is);
        fvMesh& mesh = const_cast<fvMesh&>(mesh_);
        if (points.size() != mesh.nPoints())
        {
            FatalErrorInFunction
                << file << " has " << points.size() << " points, the mesh " << mesh.nPoints()
                << exit(FatalError);
        }
        mesh.movePoints(points);
    }

public:

    TypeName("cosimExchange");

    cosimExchange(const word& name, const Time& runTime, const dictionary& dict)
    :
        fvMeshFunctionObject(name, runTime, dict),
        dir_(),
        holdEvery_(10),
        timeout_(600),
        holdAt_(-1),
        replay_(false)
    {
        read(dict);
    }

    virtual bool read(const dictionary& dict)
    {
        fvMeshFunctionObject::read(dict);
        dir_ = dict.get<fileName>("directory");
        dir_.expand();
        if (!dir_.isAbsolute())
        {
            dir_ = time_.path()/dir_;
        }
        holdEvery_ = dict.getOrDefault<label>("holdEvery", 10);
        timeout_ = dict.getOrDefault<scalar>("timeout", 600);
        replies_.clear();
        replay_ = dict.found("replies");
        if (replay_)
        {
            fileName file = dict.get<fileName>("replies");
            file.expand();
            readReplies(file.isAbsolute() ? file : time_.path()/file);
        }
        else
        {
            Foam::mkDir(dir_);
        }
        return true;
    }

    virtual bool execute()
    {
        const label i = time_.timeIndex();
        if (i != holdAt_ && (holdEvery_ <= 0 || i % holdEvery_ != 0))
        {
            return true;
        }
        string reply("go");
        if (replay_)
        {
            const auto found = replies_.find(i);
            if (found != replies_.end())
            {
                reply = found->second;
            }
        }
        else
        {
            announce(i);
            reply = awaitReply(i);
        }
        IStringStream words(reply);
        const word action(words);
        Time& runTime = const_cast<Time&>(time_);
        if (action == "go")
        {
        }
        else if (action == "write")
        {
            runTime.writeOnce();
            holdAt_ = i + 1;
        }
        else if (action == "move")
        {
            fileName file(reply.substr(reply.find(' ') + 1));
            file.expand();
            moveTo(file.isAbsolute() ? file : time_.path()/file);
        }
        else if (action == "end")
        {
            runTime.stopAt(Time::saWriteNow);
        }
        else
        {
            FatalErrorInFunction
                << "unknown reply '" << reply << "' to iteration " << i << exit(FatalError);
        }
        return true;
    }

    virtual bool write()
    {
        return true;
    }
};

defineTypeNameAndDebug(cosimExchange, 0);
addToRunTimeSelectionTable(functionObject, cosimExchange, dictionary);

} // End namespace functionObjects
} // End namespace Foam
